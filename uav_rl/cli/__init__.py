"""The kit every command line uses (`python -m uav_rl.train|evaluate|render|plot|export`):

- `parsing`: tyro parsing whose errors are one line and status 2, the registry that makes each
  field's help one paragraph (and leaves a config's chosen fields out), the flags of the config
  dataclasses (`--env.FIELD` for the env's), the typed `--world` fields;
- `runs`: strict reading of a run's config.json, the checks of a run argument and of an output
  path (before any work), and the names of default outputs;
- `flight`: the fields evaluate, render and plot share (`FlightArgs`, `PolicyArgs`), their one
  check, and the env and act function a policy source flies.
"""
