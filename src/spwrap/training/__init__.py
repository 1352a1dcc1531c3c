"""The parts of the trainer (:mod:`spwrap.trainer`): a run's seats, one phase, the schedule,
the run directory."""
