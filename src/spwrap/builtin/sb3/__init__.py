"""The built-in backends, Stable-Baselines3 PPO and SAC (``algo=ppo``, ``algo=sac``).

- :mod:`~spwrap.builtin.sb3.params`: their parameter models (``algo.*`` keys) and SB3's
  rollout-length rule (:func:`~spwrap.builtin.sb3.params.rollout_length`);
- :mod:`~spwrap.builtin.sb3.register`: their :class:`~spwrap.plugins.backend.BackendSpec`\\ s,
  registered through ``spwrap_register_backends``, and :func:`~spwrap.builtin.sb3.register.sb3_backend`,
  which makes the spec of any SB3-style algorithm (sb3-contrib's use it);
- :mod:`~spwrap.builtin.sb3.learner`: :class:`~spwrap.builtin.sb3.learner.SB3Learner`, the
  :class:`~spwrap.plugins.backend.Learner` of any SB3 model with an MLP policy;
- :mod:`~spwrap.builtin.sb3.algos`: PPO and SAC made from their parameters;
- :mod:`~spwrap.builtin.sb3.checkpoint`: the learner's checkpoint format, read back checked.

``params`` and ``register`` are light (no torch); this package's ``__init__`` imports nothing.
"""
