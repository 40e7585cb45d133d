"""CLI subcommands, one module each.

Each module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
Module level imports stay light (argparse only): heavy libraries are imported inside ``run``,
so that `sfmwb --help` is fast and a command never touches a library it does not use.
"""
