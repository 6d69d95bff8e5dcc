"""What every program of episervo shares, the ``episervo`` command and each node program
(``python -m episervo_services.X``) alike: the argument parser (``parser.py``: one-line usage
errors with close matches) and the one handler of every entry point (``exits.py``: one line
and the documented exit status). It sits low, beside the argument types
(``episervo.argtypes``), so the runtime and the simulation use it without importing the CLI."""
