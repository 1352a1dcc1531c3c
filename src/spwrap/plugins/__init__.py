"""The plugin contracts: what a third-party package implements and how spwrap finds it.

The hook specifications (:mod:`.hookspecs`), the typed registry over pluggy that core code
asks for a name (:mod:`.registry`), and one module per plugin kind: env packs
(:mod:`.envpack`), backends (:mod:`.backend`) and samplers (:mod:`.sampler`). Contracts only:
the built-in plugins live in :mod:`spwrap.builtin` and the env packs under ``plugins/``.
"""
