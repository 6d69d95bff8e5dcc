"""episervo: epipolar visual servoing of holonomic robots with panoramic cameras.

The core (this package's ``camera``, ``frames``, ``epipolar``, ``biconic`` and
``control`` modules) is pure numpy: no I/O, no networking, no plotting. The
application layer lives in ``episervo.cli`` and ``episervo.plots``; the simulator in
``sim/`` (installed as ``episervo_sim``). The layers are a contract (pyproject.toml,
docs/architecture.md), checked by ``make lint``.
"""

__version__ = "0.1.0"
