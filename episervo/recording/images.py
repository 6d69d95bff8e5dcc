"""How a recorder keeps camera images (:class:`ImagePolicy`): as they came, compressed to PNG
or JPEG, or each camera's frames as one H.264 stream; at most so many frames a second."""

from __future__ import annotations

import math

from ..messages import CompressedImageMsg, ImageMsg, MessageError, peek_header

IMAGE_FORMATS = ("raw", "png", "jpeg", "h264")


class ImagePolicy:
    """How a recorder keeps camera images. fmt: "raw" (as on the wire; MCAP's zstd chunks
    compress them losslessly), "png" (lossless), "jpeg" at ``quality``, or "h264": each
    camera's ``camera/image`` frames as one H.264 stream at ``crf`` (:mod:`episervo.video`;
    other images, such as the desired one, as PNG). max_rate_hz: keep at most that many
    ``camera/image`` frames per second of receive time (None: all); the desired image is
    always kept."""

    def __init__(
        self,
        fmt: str = "raw",
        quality: int = 80,
        max_rate_hz: float | None = None,
        crf: int = 28,
    ):
        if fmt not in IMAGE_FORMATS:
            raise ValueError(f"image format must be one of {IMAGE_FORMATS}, got {fmt!r}")
        if not 1 <= int(quality) <= 100:
            raise ValueError(f"JPEG quality must be 1-100, got {quality!r}")
        if max_rate_hz is not None and not (math.isfinite(max_rate_hz) and max_rate_hz > 0):
            raise ValueError(f"image rate must be > 0 Hz, got {max_rate_hz!r}")
        self.fmt, self.quality = fmt, int(quality)
        self.crf = crf
        self.encoders: dict = {}  # key -> VideoEncoder (h264)
        self.no_video: dict[str, str] = {}  # key -> why its frames are kept as PNG instead
        self.not_encoded = 0
        if fmt == "h264":
            from ..video import VideoEncoder

            VideoEncoder(crf)  # the settings are checked now, not at the first frame
        self.min_gap_ns = int(1e9 / max_rate_hz) if max_rate_hz else 0
        self._next_ns: int | None = None  # when the next camera frame is due
        self.skipped = 0

    def apply(self, key: str, payload: bytes, receive_ns: int) -> bytes | None:
        """The payload to record (compressed when asked), or None for a frame left out."""
        if self.fmt == "raw" and not self.min_gap_ns:
            return payload
        try:
            if peek_header(payload)[0] != ImageMsg.SCHEMA:
                return payload
            camera = key.endswith("/camera/image")
            if camera and self.min_gap_ns:
                # a frame is due every gap (a tenth of it early still counts: frames jitter)
                due = self._next_ns
                if due is not None and receive_ns < due - self.min_gap_ns // 10:
                    self.skipped += 1
                    return None
                late = due is None or receive_ns > due + self.min_gap_ns
                self._next_ns = (receive_ns if late else due) + self.min_gap_ns
            if self.fmt == "raw":
                return payload
            img = ImageMsg.decode(payload)
            if self.fmt == "h264":
                if camera and key not in self.no_video:
                    return self._video(key, img)
                return CompressedImageMsg.from_image(img, "png").encode()
            return CompressedImageMsg.from_image(img, self.fmt, self.quality).encode()
        except (MessageError, ValueError):
            return payload  # kept as it came

    def _video(self, key: str, img: ImageMsg) -> bytes:
        """The frame in its camera's stream; a camera whose frames cannot be encoded (an odd
        size, an encoder error) is kept as PNG from then on (``not_encoded``), so that one
        key never mixes the two."""
        from ..video import VideoEncoder

        enc = self.encoders.get(key)
        try:
            if enc is None or not enc.takes(img):
                enc = self.encoders[key] = VideoEncoder(self.crf)  # a new size: a new stream
            return enc.encode(img).encode()
        except Exception as exc:
            self.no_video[key] = f"{type(exc).__name__}: {exc}"
            self.not_encoded += 1
            return CompressedImageMsg.from_image(img, "png").encode()

    def status(self) -> dict:
        """What the recorder's status says of its images."""
        return {
            "images_left_out": self.skipped,
            "images_not_encoded": self.not_encoded,
            "not_encoded_why": dict(self.no_video),
        }

    def restart(self) -> None:
        """A new file begins: each video stream starts again at a keyframe."""
        for enc in self.encoders.values():
            enc.restart()
