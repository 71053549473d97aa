"""Plant simulators (the 'truth' a run is scored against). Never imported by the core."""
