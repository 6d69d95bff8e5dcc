"""Process entry points (camera, tracker, controller, base, router) -- added with the Zenoh
services; the in-process simulation lives in ``sim`` and ``episervo simulate``."""
