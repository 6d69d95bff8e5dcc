"""H.264 for recordings: a camera's frames as a video stream, and back (PyAV's FFmpeg).

A recording at 30 Hz keeps one image every 33 ms; consecutive frames differ little, and a
video codec keeps only the difference: about 4.5 KB a 640 x 640 frame of the paper run at the
default crf 28 against about 75 KB as JPEG 80 (docs/recording.md). The stream is made for
Foxglove's ``CompressedVideo`` as it is: Annex B, one frame per message, no B-frames, the SPS
and PPS repeated with every keyframe, a keyframe every ``keyframe_every`` frames (a reader or
a damaged file recovers at the next one).

Lossy, like JPEG: replay and re-run see the decoded frames (PSNR about 32 dB on the paper
run at crf 28, 34 dB at crf 25), not the camera's.
"""

from __future__ import annotations

from fractions import Fraction

from .errors import ConfigError
from .messages import CompressedVideoMsg, ImageMsg, MessageError

#: x264 presets from fast to small (veryfast: about 3.5 ms a 640 x 640 frame here)
PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium")


def _av():
    try:
        import av
    except ImportError:  # pragma: no cover - a dependency of the project
        raise ConfigError("H.264 recording needs PyAV (pip install av)") from None
    return av


class VideoEncoder:
    """Frames of one camera -> :class:`CompressedVideoMsg` (see the module docstring).

    crf: x264's constant rate factor (0-51; lower is better and larger). preset: one of
    :data:`PRESETS`. keyframe_every: frames between keyframes. A frame of another size or
    encoding than the first is an error (a new calibration: start a new encoder)."""

    def __init__(self, crf: int = 28, preset: str = "veryfast", keyframe_every: int = 30):
        if not 0 <= int(crf) <= 51:
            raise ValueError(f"H.264 crf must be 0-51, got {crf!r}")
        if preset not in PRESETS:
            raise ValueError(f"H.264 preset must be one of {PRESETS}, got {preset!r}")
        if int(keyframe_every) < 1:
            raise ValueError(f"keyframe interval must be >= 1 frame, got {keyframe_every!r}")
        self.crf, self.preset, self.gop = int(crf), preset, int(keyframe_every)
        self._cc = None
        self._shape: tuple[int, int, str] | None = None
        self.frames = 0
        self._force = False

    def takes(self, img: ImageMsg) -> bool:
        """True when ``img`` fits this stream (no frame yet, or the same size and encoding)."""
        return self._shape is None or self._shape == (img.width, img.height, img.encoding)

    def restart(self) -> None:
        """The next frame is a keyframe (a new file starts: it must decode alone)."""
        self._force = True

    def _open(self, img: ImageMsg):
        av = _av()
        if img.width % 2 or img.height % 2:
            raise ValueError(
                f"H.264 (yuv420p) needs an even image size, got {img.width}x{img.height}"
            )
        cc = av.CodecContext.create("libx264", "w")
        cc.width, cc.height = img.width, img.height
        cc.pix_fmt = "yuv420p"
        cc.time_base = Fraction(1, 30)
        cc.framerate = Fraction(30)
        cc.options = {
            "preset": self.preset,
            "tune": "zerolatency",  # one frame in, one packet out: no lookahead, no B-frames
            "crf": str(self.crf),
            "g": str(self.gop),
            "bf": "0",
            "x264-params": "repeat-headers=1",
        }
        self._cc, self._shape = cc, (img.width, img.height, img.encoding)

    def encode(self, img: ImageMsg) -> CompressedVideoMsg:
        av = _av()
        if self._cc is None:
            self._open(img)
        elif not self.takes(img):
            raise ValueError(
                f"a {img.width}x{img.height} {img.encoding} frame in a stream of "
                f"{self._shape[0]}x{self._shape[1]} {self._shape[2]} frames"
            )
        fmt = "gray" if img.encoding == "mono8" else "bgr24"
        frame = av.VideoFrame.from_ndarray(img.to_array(), format=fmt)
        frame.pts = self.frames
        if self._force:
            frame.pict_type = av.video.frame.PictureType.I
            self._force = False
        try:
            packets = self._cc.encode(frame)
        except av.error.FFmpegError as exc:
            raise ValueError(f"x264 cannot encode frame {self.frames}: {exc}") from None
        if len(packets) != 1:  # pragma: no cover - zerolatency gives one packet per frame
            raise RuntimeError(f"x264 gave {len(packets)} packets for one frame")
        p = packets[0]
        msg = CompressedVideoMsg(
            stamp=img.stamp,
            seq=img.seq,
            width=img.width,
            height=img.height,
            encoding=img.encoding,
            format="h264",
            keyframe=bool(p.is_keyframe),
            frame=self.frames,
            data=bytes(p),
        )
        self.frames += 1
        return msg


class VideoDecoder:
    """:class:`CompressedVideoMsg` of one stream -> :class:`ImageMsg`. A frame before the
    first keyframe, or after a missing one (``frame`` not following), raises MessageError
    until the next keyframe; so does a frame that does not decode."""

    def __init__(self):
        self._cc = None
        self._next: int | None = None  # the frame that may follow

    def decode(self, msg: CompressedVideoMsg) -> ImageMsg:
        av = _av()
        if not msg.keyframe and msg.frame != self._next:
            self._next = None
            raise MessageError(f"H.264 frame {msg.frame} without its predecessors (no keyframe)")
        if msg.keyframe or self._cc is None:
            self._cc = av.CodecContext.create("h264", "r")
        try:
            frames = self._cc.decode(av.Packet(msg.data))
        except av.error.FFmpegError as exc:
            self._next = None
            raise MessageError(f"H.264 frame {msg.frame} does not decode: {exc}") from None
        if len(frames) != 1 or (frames[0].width, frames[0].height) != (msg.width, msg.height):
            self._next = None
            raise MessageError(
                f"H.264 frame {msg.frame} does not decode to one {msg.width}x{msg.height} image"
            )
        fmt = "gray" if msg.encoding == "mono8" else "bgr24"
        self._next = msg.frame + 1
        return ImageMsg.from_array(frames[0].to_ndarray(format=fmt), msg.stamp, msg.seq)
