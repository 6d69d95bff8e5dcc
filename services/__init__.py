"""Process entry points (camera, tracker, controller, base, router, ...): one node each.

The folder is ``services/``; the package installs as ``episervo_services`` (a generic
``services`` would collide with a user's own). Imported by its folder name, it says so."""

if __name__ == "services":
    import sys

    _HINT = (
        "the node programs install as episervo_services now: python -m episervo_services.X, "
        'module = "episervo_services.X" in launch files (not services.X)'
    )
    if sys.argv and sys.argv[0] == "-m":  # python -m services.X: one line, a usage error
        sys.exit(f"error: {_HINT}")  # exit status 1
    raise ImportError(_HINT)
