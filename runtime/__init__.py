"""The application, in four parts by what they are:

- :mod:`.cli`: the command line (`vrfighter ...`): the subcommand table and one thin ``cmd_*``
  module per subcommand (parse, call the library, print);
- :mod:`.app`: the application as a library: the session loop and its threads, animator, fighter,
  command bus, supervisor console, session log and report, search worker, optional devices;
- :mod:`.render`: the moderngl renderer (scene, views, presenters, window, stills);
- :mod:`.data`: data-directory resolution, dataset download, cache locations.

May import every other package; nothing outside :mod:`.cli` imports a ``cmd_*`` module.
"""
