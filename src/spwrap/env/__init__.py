"""Everything between a pack's ParallelEnv and a learner: teams and who won (:mod:`.teams`),
the thesis' reward (:mod:`.rewards`), ``env.wrappers`` on one env (:mod:`.wrappers`) or on a
batched core (:mod:`.batched`), one running episode seen from a learner team
(:mod:`.copies`), one ``act()`` per distinct opponent (:mod:`.opponents`), a user's env
function named in a run (:mod:`.envref`), and the self-play VecEnvs (:mod:`.vec`)."""
