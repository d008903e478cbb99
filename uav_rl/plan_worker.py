"""A worker process of `planner.plan_each`: `python -m uav_rl.plan_worker JOBS.pkl` replaces its
file of pickled queries (layout, start, goal, clearance, border) with their paths."""

import pathlib
import pickle
import sys

from uav_rl.planner import plan_one

if __name__ == "__main__":
    job_file = pathlib.Path(sys.argv[1])
    jobs = pickle.loads(job_file.read_bytes())
    job_file.write_bytes(pickle.dumps([plan_one(*job) for job in jobs]))
