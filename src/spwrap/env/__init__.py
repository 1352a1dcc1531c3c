"""The environment side around the self-play VecEnvs: ``env.wrappers`` applied to a pack's env
(:mod:`.wrappers`) or to its batched core (:mod:`.batched_wrappers`, :mod:`.batched_wrapping`),
the thesis' reward (:mod:`.rewards`), one ``act()`` per distinct opponent (:mod:`.opponents`)
and a user's env function named in a run (:mod:`.envref`).

The VecEnvs themselves are :mod:`spwrap.selfplay`, :mod:`spwrap.batched` and
:mod:`spwrap.gym_view`, one env copy :mod:`spwrap.envcopy`: their import paths are public."""
