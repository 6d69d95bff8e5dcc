import numpy as np
import pytest

from episervo.camera import default_camera


@pytest.fixture(scope="session")
def camera():
    return default_camera()


def random_scene_points(rng: np.random.Generator, n: int, camera) -> np.ndarray:
    """(n, 3) points in the mirror frame, metres, all with an image: directions below the rim
    elevation, distances 1-20 m."""
    el_max = camera.elevation_at_radius(camera.rim_px * 0.98)
    el = rng.uniform(np.radians(-60), el_max, n)
    az = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(1.0, 20.0, n)
    return np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az),
                            r * np.sin(el)])


def wait_for(pred, timeout: float, poll: float = 0.02) -> bool:
    """Wait until ``pred()`` holds, re-checking every ``poll`` s, at most ``timeout`` s."""
    import threading
    import time

    tick = threading.Event()           # never set: its wait() is a bounded pause between checks
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        tick.wait(poll)
    return pred()
