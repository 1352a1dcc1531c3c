"""The self-play VecEnvs that a learner trains on: :mod:`.selfplay` over E copies of a
ParallelEnv, :mod:`.batched` over a pack's batched core, and the single-copy gymnasium view
:mod:`.gym_view`."""
