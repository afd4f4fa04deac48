"""Layer 4, the ``ehdjax`` commands: one module per command (``simulate``, ``sweep``,
``response``), the shared argument types, output folders, plotting and the process's
environment, and the one builder from an experiment's runs to scenes.
"""
