"""The parts of the trainer (:mod:`spwrap.trainer`): a run's seats (``parts``), one phase
(``phase``), the schedule of phases (``schedule``), the committed state (``ledger``) and the
run directory (``rundir``)."""
