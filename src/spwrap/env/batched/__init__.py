"""The config's ``env.wrappers`` on a pack's batched core: the numpy wrappers themselves
(:mod:`.wrappers`) and which spec has one, applied to a core (:mod:`.apply`)."""
