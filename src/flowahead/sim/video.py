"""An MP4 of a Recording's camera stream."""

from __future__ import annotations

from pathlib import Path

import imageio_ffmpeg

from flowahead.errors import RecordingError
from flowahead.files import atomic_path
from flowahead.io.recording import Recording
from flowahead.progress import track


def write_video(recording: Recording | str | Path, out_mp4: str | Path) -> Path:
    """Encode the ``image`` stream as H.264 MP4 at the Recording's frame rate, atomically.

    Parameters
    ----------
    recording : Recording or path-like
        A Recording with images.
    out_mp4 : path-like
        Destination video.

    Returns
    -------
    Path
        ``out_mp4``.
    """
    rec = recording if isinstance(recording, Recording) else Recording.load(recording)
    if not rec.has("image"):
        raise RecordingError("recording has no dataset 'image' to make a video of")
    if rec.n_frames == 0:
        raise RecordingError("recording has no frames to make a video of")
    out_mp4 = Path(out_mp4)
    size = (int(rec.attrs["width"]), int(rec.attrs["height"]))
    with atomic_path(out_mp4) as tmp:
        # The temporary name has no .mp4 suffix, so name the container explicitly;
        # yuv420p needs even sizes, which macro_block_size=2 pads to.
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            size,
            fps=rec.rate_hz,
            codec="libx264",
            quality=7,
            pix_fmt_out="yuv420p",
            macro_block_size=2,
            output_params=["-f", "mp4"],
        )
        writer.send(None)
        try:
            for _, image in track(rec.iter_images(), "encoding video", total=rec.n_frames):
                writer.send(image)
        finally:
            writer.close()
        # imageio-ffmpeg does not report how ffmpeg ended: an empty output is no video, and
        # must not replace one (not bad input: ffmpeg or its environment failed).
        if not tmp.is_file() or tmp.stat().st_size == 0:
            raise RuntimeError(f"ffmpeg wrote no video for {out_mp4}")
    return out_mp4
