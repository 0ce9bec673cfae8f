"""Offscreen video of simulated gaits, side by side, camera following the pelvis.

Uses MuJoCo's renderer offscreen: the ``gaitpredict`` command sets ``MUJOCO_GL=egl`` unless it is
set (``osmesa`` uses OSMesa instead); a program importing the package sets it before importing
MuJoCo. The project's setup installs the system libraries. Frames are written with imageio's bundled ffmpeg.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from gaitpredict.errors import GaitError


def _renderer(model, width: int, height: int):
    import mujoco

    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # the GL backend is a system dependency: report it in one line
        raise GaitError(f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL', '(unset)')} ({exc}); "
                        "set MUJOCO_GL=egl (or osmesa) before MuJoCo is imported, and install libegl1 / libosmesa6 "
                        "(make system-deps)") from None


def render_frames(qpos_tracks: list[np.ndarray], dt_s: float, *, model_cfg=None, body=None, fps: int = 30,
                  width: int = 480, height: int = 400, max_seconds: float | None = None) -> np.ndarray:
    """Frames (nframe x height x width*ntrack x 3) of qpos tracks (each nstep x nq) side by side;
    ``body``: a condition's soles and added masses (``skeleton.BodyChanges``), drawn."""
    import mujoco

    from gaitpredict.model import skeleton
    model = skeleton.load_model(model_cfg or skeleton.ModelConfig(), body or skeleton.BodyChanges())
    data = mujoco.MjData(model)
    renderer = _renderer(model, width, height)
    n = max(len(q) for q in qpos_tracks)
    if max_seconds is not None:
        n = min(n, int(max_seconds / dt_s))
    stride = max(int(round(1.0 / (fps * dt_s))), 1)
    frames = []
    try:
        for i in range(0, n, stride):
            row = []
            for q in qpos_tracks:
                data.qpos[:] = q[min(i, len(q) - 1)]
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera="side")
                row.append(renderer.render())
            frames.append(np.concatenate(row, axis=1))
    finally:
        renderer.close()
    return np.array(frames)


def write_video(frames: np.ndarray, path: str | Path, fps: int = 30) -> Path:
    """mp4 (H.264), webm (VP9) or gif by extension."""
    import imageio.v3 as iio

    from gaitpredict.rundir import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ext = path.suffix.lower()
    if ext not in (".gif", ".mp4", ".webm"):
        raise GaitError(f"{path}: video format must be .mp4, .webm or .gif")
    with atomic_path(path) as tmp:
        if ext == ".gif":
            iio.imwrite(tmp, frames[:, ::2, ::2], duration=1000 / fps, loop=0, extension=".gif")
        else:
            import imageio

            codec, params = ("libx264", []) if ext == ".mp4" else ("libvpx-vp9", ["-crf", "32", "-b:v", "0"])
            with imageio.get_writer(tmp, fps=fps, codec=codec, macro_block_size=8, ffmpeg_params=params,
                                    ffmpeg_log_level="error") as w:
                for f in frames:
                    w.append_data(f)
    return path


def render_rollouts(tracks: list[tuple[object, str]], path: str | Path, *, model_cfg=None, fps: int = 30,
                    max_seconds: float | None = None) -> Path:
    """Render rollouts (``Rollout`` or qpos arrays with their dt) side by side into ``path``."""
    qs = [t[0].qpos for t in tracks]
    dt = tracks[0][0].dt_s
    frames = render_frames(qs, dt, model_cfg=model_cfg, fps=fps, max_seconds=max_seconds)
    return write_video(frames, path, fps)
