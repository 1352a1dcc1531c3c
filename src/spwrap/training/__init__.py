"""The alternating self-play loop (:mod:`.trainer`) and its parts: a run's seats (``seats``),
one phase (``phase``), the schedule of phases (``schedule``), the committed state (``ledger``),
the in-training gauntlet (``online_gauntlet``), starting a run (``launch``), its progress on a terminal (``progress``) and the memory
estimate made before anything is built (``memory``)."""
