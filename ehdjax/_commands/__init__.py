"""Layer 4, the ``ehdjax`` commands: one module per command (``simulate``, ``sweep``,
``response``), and what they share: argument types, output folders written whole or not
at all, progress and exit codes, plotting, and the process's environment.
"""
