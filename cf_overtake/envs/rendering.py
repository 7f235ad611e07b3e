"""Write the frames of an episode (``env.render()`` with ``render_mode="rgb_array"``) to mp4.

Uses imageio with the ffmpeg binary that ``imageio-ffmpeg`` ships (no system ffmpeg).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

__all__ = ["write_episode_video"]


def write_episode_video(frames: Iterable[np.ndarray], path: str | Path, fps: float = 50.0) -> Path:
    """Encode RGB frames (each (H, W, 3) uint8, all the same size) as an H.264 mp4.

    :param frames: the frames, in order.
    :param path: output file (parent folders are created); ``.mp4`` is the expected suffix.
    :param fps: frames per second (Hz); the env's ``metadata["render_fps"]`` plays in real time.
    :returns: the path written.
    :raises ValueError: no frames, frames of different sizes, or not RGB uint8 images.
    """
    import imageio.v2 as imageio  # imported here: only video writing needs it

    if not (fps > 0 and np.isfinite(fps)):
        raise ValueError(f"fps must be a positive frame rate (Hz), got {fps!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    shape: tuple[int, ...] | None = None
    count = 0
    with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=16) as writer:
        for frame in frames:
            image = np.asarray(frame)
            if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
                raise ValueError(
                    f"frame {count} must be an (H, W, 3) uint8 RGB image, "
                    f"got {image.shape} {image.dtype}"
                )
            if shape is None:
                shape = image.shape
            elif image.shape != shape:
                raise ValueError(f"frame {count} has shape {image.shape}, the first had {shape}")
            writer.append_data(image)
            count += 1
    if count == 0:
        path.unlink(missing_ok=True)
        raise ValueError("no frames to write: render the episode with render_mode='rgb_array'")
    return path
