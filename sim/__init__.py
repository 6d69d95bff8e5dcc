"""Simulated world and devices for episervo: scene, ideal camera, holonomic base, scenarios.

The folder is ``sim/``; the package installs as ``episervo_sim`` (a generic ``sim`` would
collide with a user's own). Imported by its folder name, it says so."""

if __name__ == "sim":
    import sys

    _HINT = (
        "the simulation package installs as episervo_sim now: python -m episervo_sim.X, "
        'module = "episervo_sim.X" in launch files (not sim.X)'
    )
    if sys.argv and sys.argv[0] == "-m":  # python -m sim.X: one line, a usage error
        sys.exit(f"error: {_HINT}")  # exit status 1
    raise ImportError(_HINT)
