"""The application as a library: the session loop and its threads (``session``), the animator,
the fighter's state machine, the command bus and scripts, the supervisor console, the session log,
the session report, the search worker, the rig's optional devices and the database's report
pictures. Knows nothing of the command line."""
