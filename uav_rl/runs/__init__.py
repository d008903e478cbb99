"""The run layer: a training run on disk and the policies it leaves.

- `files`: the one atomic writer, JSON lines, CSV, and the one reader of a run's config.json.
- `checkpoint`: orbax checkpoints of the `TrainState` that resume a run exactly.
- `loop`: `train_run`, which compiles the learner's programs, drives the iterations and reports
  each one's records to a list of sinks; `sinks`: metrics.jsonl, progress.csv, TensorBoard and
  the printed progress line.
- `evaluate`: test-split evaluation of params or of a run directory (no trainer built).
- `policies`: run directories, shipped policies (`pretrained:NAME`), policies and their
  sources (a run, `pretrained:NAME`, `greedy`, `oracle`).
"""
