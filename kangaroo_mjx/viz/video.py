"""Videos of simulated runs, from MuJoCo's offscreen renderer (``MUJOCO_GL=egl``)."""

from __future__ import annotations

import os

import numpy as np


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
    import mujoco
    from PIL import Image
    try:
        renderer = mujoco.Renderer(m, height=360, width=480)
    except Exception as e:  # no GL context on this machine
        return (f"video skipped: no OpenGL context could be made (MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL')}): {type(e).__name__}: {e}")
    d = mujoco.MjData(m)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = 4.5, 135.0, -12.0
    t = np.asarray(log.t_s)
    dt_log = float(t[1] - t[0])
    stride = max(1, int(round(1.0 / (fps * dt_log))))
    frames = []
    push = np.linalg.norm(np.asarray(log.push_W), axis=-1)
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
        frames.append(Image.fromarray(img))
    renderer.close()
    frames[0].save(path, save_all=True, append_images=frames[1:],
                   duration=int(1000 * stride * dt_log), loop=0)
    return f"video: {path} ({len(frames)} frames, {stride * dt_log * 1e3:.0f} ms apart)"
