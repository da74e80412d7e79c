"""Videos of simulated runs, from MuJoCo's offscreen renderer (``MUJOCO_GL=egl``)."""

from __future__ import annotations

import os

import numpy as np


def _frames(m, log, stride: int, height: int = 360, width: int = 480):
    """RGB frames [H, W, 3] of one robot's log every ``stride`` samples (an orange border while
    it is pushed); raises where no GL context can be made."""
    import mujoco

    renderer = mujoco.Renderer(m, height=height, width=width)
    d = mujoco.MjData(m)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = 4.5, 135.0, -12.0
    t = np.asarray(log.t_s)
    push = np.linalg.norm(np.asarray(log.push_W), axis=-1)
    frames = []
    for i in range(0, len(t), stride):
        d.qpos[:] = np.asarray(log.qpos[i], float)
        mujoco.mj_forward(m, d)
        cam.lookat[:] = [d.qpos[0], d.qpos[1], 0.75]
        renderer.update_scene(d, camera=cam)
        img = renderer.render()
        if push[max(0, i - stride):i + 1].max() > 0:  # orange frame while pushed
            img = img.copy()
            img[:8], img[-8:], img[:, :8], img[:, -8:] = (255, 140, 0), (255, 140, 0), \
                (255, 140, 0), (255, 140, 0)
        frames.append(img)
    renderer.close()
    return frames


def _stride(log, fps):
    t = np.asarray(log.t_s)
    dt_log = float(t[1] - t[0])
    return max(1, int(round(1.0 / (fps * dt_log)))), dt_log


def _no_gl(e):
    return (f"video skipped: no OpenGL context could be made (MUJOCO_GL="
            f"{os.environ.get('MUJOCO_GL')}): {type(e).__name__}: {e}")


def render_gif(m, log, path, fps: int = 25) -> str:
    """GIF of one robot's logged motion, the camera following the base, an orange frame while
    it is pushed.

    Args:
      m: the MuJoCo model the log was simulated with.
      log: one robot's ``TickLog`` (``t_s``, ``qpos``, ``push_W``).
      path: GIF file to write.
      fps: frames per second of the video.

    Returns:
      A one-line message: what was written, or why no video could be made (no OpenGL context
      on this machine: ``MUJOCO_GL=egl`` needs an EGL driver).
    """
    from PIL import Image

    stride, dt_log = _stride(log, fps)
    try:
        frames = [Image.fromarray(f) for f in _frames(m, log, stride)]
    except Exception as e:  # no GL context on this machine
        return _no_gl(e)
    frames[0].save(path, save_all=True, append_images=frames[1:],
                   duration=int(1000 * stride * dt_log), loop=0)
    return f"video: {path} ({len(frames)} frames, {stride * dt_log * 1e3:.0f} ms apart)"


def render_side_by_side(m, logs, labels, path, fps: int = 25) -> str:
    """GIF of several robots' logs side by side (same time axis), each labelled; a log that
    ends early (a fall) holds its last frame. Returns a one-line message as ``render_gif``."""
    from PIL import Image, ImageDraw

    stride, dt_log = _stride(logs[0], fps)
    try:
        clips = [_frames(m, lg, stride) for lg in logs]
    except Exception as e:  # no GL context on this machine
        return _no_gl(e)
    n = max(len(c) for c in clips)
    frames = []
    for k in range(n):
        row = np.concatenate([c[min(k, len(c) - 1)] for c in clips], axis=1)
        img = Image.fromarray(row)
        draw = ImageDraw.Draw(img)
        w = row.shape[1] // len(clips)
        for j, lab in enumerate(labels):
            draw.text((j * w + 14, 12), lab, fill=(255, 255, 255))  # on the dark sky
        draw.text((14, row.shape[0] - 24), f"t = {k * stride * dt_log:5.2f} s", fill=(0, 0, 0))
        frames.append(img)
    frames[0].save(path, save_all=True, append_images=frames[1:],
                   duration=int(1000 * stride * dt_log), loop=0)
    return f"video: {path} ({len(frames)} frames of {len(clips)} runs side by side)"
