"""Frames and video of a rollout (MuJoCo's offscreen renderer).

Offscreen rendering needs an OpenGL backend: MuJoCo's ``MUJOCO_GL`` environment
variable names it (see :mod:`planner.simulate`: ``egl``, Debian's ``libegl1`` with Mesa,
works without a display or a GPU; else ``osmesa``, ``libosmesa6``). A machine with
neither gets :class:`RenderUnavailable`, whose message says what is missing; nothing
is faked. A video needs an ``ffmpeg`` executable: the one on ``PATH``, or the one the
``imageio-ffmpeg`` package ships (``pip install 'gaitplan[video]'``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from planner.errors import InvalidInputError

WIDTH, HEIGHT = 640, 480
_BACKEND_PACKAGES = {"egl": "libegl1 (Debian; Mesa's EGL)", "osmesa": "libosmesa6 (Debian)"}


class RenderUnavailable(InvalidInputError):
    """Offscreen rendering or video encoding is not possible on this machine (the message says why)."""

    def __init__(self, flag: str, reason: str) -> None:
        super().__init__(flag, "", reason)


def check_rendering(flag: str) -> None:
    """Raise RenderUnavailable now (before a rollout) if no OpenGL backend works."""
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1 1 .1' type='plane'/></worldbody></mujoco>")
    _renderer(model, flag).close()


def _renderer(model: mujoco.MjModel, flag: str = "render") -> mujoco.Renderer:
    from planner.simulate import GL_BACKEND

    backend = GL_BACKEND or "glfw"
    if backend in ("glfw", "enable", "enabled", "on", "true", "1") and not os.environ.get("DISPLAY"):
        raise RenderUnavailable(flag, "offscreen rendering is not available: MuJoCo needs an OpenGL backend and "
                                "neither EGL (Debian package libegl1) nor OSMesa (libosmesa6, with MUJOCO_GL=osmesa) "
                                "is installed, and there is no display for GLFW")
    try:
        return mujoco.Renderer(model, HEIGHT, WIDTH)
    except Exception as exc:  # the backend's library is missing or has no usable device
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RenderUnavailable(flag, f"offscreen rendering is not available: MuJoCo's OpenGL backend "
                                f"MUJOCO_GL={backend} does not work here ({first}); it needs "
                                f"{_BACKEND_PACKAGES.get(backend, 'an OpenGL library and a display')}") from None


def _camera(report_qpos: list[np.ndarray]) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance = 2.4
    cam.azimuth = 100.0
    cam.elevation = -12.0
    return cam


def render_frames(model: mujoco.MjModel, frames_qpos: list[np.ndarray], flag: str = "render") -> list[np.ndarray]:
    """RGB images (H, W, 3) of the recorded states; the camera follows the base."""
    if not frames_qpos:
        return []
    renderer = _renderer(model, flag)
    data = mujoco.MjData(model)
    cam = _camera(frames_qpos)
    images = []
    try:
        for qpos in frames_qpos:
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            cam.lookat[:] = (qpos[0], qpos[1], max(0.0, qpos[2] - 0.2))
            renderer.update_scene(data, camera=cam)
            images.append(renderer.render().copy())
    finally:
        renderer.close()
    return images


def write_frames(images: list[np.ndarray], directory: str | Path) -> list[Path]:
    """PNG files ``frame_00000.png`` ... in ``directory`` (created)."""
    import matplotlib.image

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, img in enumerate(images):
        path = out / f"frame_{i:05d}.png"
        matplotlib.image.imsave(path, img)
        paths.append(path)
    return paths


def ffmpeg_executable() -> str:
    """The ffmpeg to encode with, or RenderUnavailable naming what to install."""
    exe = shutil.which("ffmpeg")
    if exe:
        return exe
    try:
        import imageio_ffmpeg  # type: ignore[import-not-found]

        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except Exception:
        raise RenderUnavailable("--video", "needs ffmpeg: none on PATH and the imageio-ffmpeg package is not "
                                "installed (pip install 'gaitplan[video]'); --frames DIR writes PNG frames "
                                "without it") from None


def write_video(images: list[np.ndarray], path: str | Path, fps: float, ffmpeg: str | None = None) -> Path:
    """H.264 MP4 of the images (ffmpeg reads raw RGB frames on its stdin)."""
    exe = ffmpeg or ffmpeg_executable()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    h, w = images[0].shape[:2]
    cmd: list[Any] = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
                      "-r", f"{fps:g}", "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", str(out)]
    proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(img).tobytes() for img in images),
                          capture_output=True, check=False)
    if proc.returncode != 0:
        why = proc.stderr.decode(errors="replace").strip()
        raise RenderUnavailable("--video", f"ffmpeg failed ({proc.returncode}): {why}")
    return out
