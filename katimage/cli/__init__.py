"""Command-line interface. ``katimage FOLDER`` runs the batch; subcommands do one step each.

Each subcommand is a module here with ``add_parser(subparsers)`` and ``run(args) -> int``;
heavy imports happen inside ``run`` so that ``katimage --help`` stays fast.
"""
