"""Routes: teach a path once as a sequence of key images, then repeat it by servoing to each
key in turn (issue 27).

- :mod:`.keys`: when the teach run takes a key image (pure).
- :mod:`.switching`: when a repeat moves on from one key to the next, and how it ends (pure).
- :mod:`.folder`: a route on disk (``route.toml`` and one image per key), loaded and checked.
"""

from .keys import KeyPolicy, key_due
from .switching import SwitchPolicy, switch_due

__all__ = ["KeyPolicy", "SwitchPolicy", "key_due", "switch_due"]
