"""spwrap backend ``ppo_jax``: PPO whose update of one rollout is one jitted JAX call."""
