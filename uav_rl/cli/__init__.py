"""The kit every command line uses (`python -m uav_rl.train|evaluate|render|plot|export`):

- `parsing`: tyro parsing whose errors are one line and status 2, the flags of the config
  dataclasses, the typed `--world` field;
- `runs`: strict reading of a run's config.json, the checks of a run directory argument and the
  names of default outputs;
- `flight`: the fields evaluate, render and plot share (`FlightArgs`, `PolicyArgs`), their one
  check, and the env and act function a policy source flies.
"""
