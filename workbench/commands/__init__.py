"""One module per ``workbench`` sub-command. Each defines ``add_parser(subparsers)`` and ``run(args)``.

``run`` returns a JSON-serialisable result (written where ``--json`` says) or ``None``. It raises
:class:`scanner_io.errors.InputError` for bad input; the CLI turns that into exit code 2.
"""
