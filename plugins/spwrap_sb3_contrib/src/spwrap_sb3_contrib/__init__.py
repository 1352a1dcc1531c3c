"""spwrap backends from sb3-contrib: ``algo=tqc`` and ``algo=trpo`` (see ``plugin.py``)."""
