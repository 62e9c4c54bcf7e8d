"""The application.

Owns the command line (`vrfighter ...`), the main loop and its threads, fighter behaviour, the
supervisor console, the renderer and presenters, the session log, data-directory resolution and
dataset download, and the benchmark harness. May import every other package.
"""
