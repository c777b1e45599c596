"""Video of recorded episodes: MuJoCo's offscreen renderer driven by the recorded joint states
and ball positions (no re-simulation, no rclpy).

Each frame sets the model's arm joints to the recorded ``q`` and the ball's free joint to the
recorded ball position, runs ``mujoco.mj_forward`` (kinematics only matter) and renders with
``mujoco.Renderer``. Output: an animated GIF (Pillow) or an MP4 (imageio-ffmpeg, when
installed), and a contact sheet PNG of key frames - the start, the ball at its highest above
the rim plane ("ball up"), the downward rim crossing ("t_c") and the ball in the cup (the
first tick of the final stay in the cup) or the end.

Offscreen OpenGL: MuJoCo picks its backend from ``MUJOCO_GL`` *when mujoco is first
imported*. ``import ballcup_ros`` sets ``MUJOCO_GL=egl`` if unset and mujoco is not imported yet; EGL
works with Debian's ``libegl1`` (plus a Mesa driver, ``libegl-mesa0``); ``MUJOCO_GL=osmesa``
needs ``libosmesa6``. :func:`check_offscreen` says what is wrong when neither works.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Sequence

import mujoco
import numpy as np

from ballcup_ros.io.replay import recompute_result
from ballcup_ros.robot.description import robot_description
from ballcup_ros.sim.config import load_sim_config
from ballcup_ros.sim.model import build_model
from ballcup_ros.task.reward import rim_heights

__all__ = ["RenderError", "check_offscreen", "key_frames", "EpisodeRenderer", "write_gif",
           "write_mp4", "contact_sheet", "render_episode"]


class RenderError(RuntimeError):
    """No offscreen OpenGL context (the message says which package to install), or a frame
    cannot be written."""


def check_offscreen(width: int = 64, height: int = 48) -> str:
    """Create a tiny ``mujoco.Renderer``; returns the backend (``MUJOCO_GL``) that worked.

    Raises
    ------
    RenderError
        Naming the backend, MuJoCo's error and the Debian package to install.
    """
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    backend = os.environ.get("MUJOCO_GL", "") or "glfw (default)"
    try:
        r = mujoco.Renderer(model, height, width)
        r.close()
    except Exception as exc:  # noqa: BLE001 - every GL failure is reported the same way
        raise RenderError(
            f"no offscreen OpenGL context with MUJOCO_GL={backend}: {type(exc).__name__}: {exc}. "
            "Set MUJOCO_GL=egl (Debian: apt-get install libegl1 libegl-mesa0) or "
            "MUJOCO_GL=osmesa (apt-get install libosmesa6) before starting") from None
    return backend


def key_frames(record, result=None) -> dict[str, int]:
    """Tick indices of the key moments of an episode.

    Parameters
    ----------
    record : EpisodeRecord
    result : EpisodeResult, optional
        Its score (default: computed with the shipped cup).

    Returns
    -------
    dict
        ``{"start": 0, "ball up": i, "t_c": j, "in the cup": k, "end": n-1}``; ``t_c`` only with
        a downward rim crossing, ``in the cup`` only when the episode ends with the ball in
        the cup (the first tick of that final stay).
    """
    if result is None:
        result = recompute_result(record)
    n = len(record.t)
    h = rim_heights(record.ball_pos, record.cup_pos, record.cup_axis)
    out = {"start": 0, "ball up": int(np.argmax(h))}
    t_c = result.t_c
    if t_c is not None:
        out["t_c"] = int(min(np.searchsorted(record.t, t_c), n - 1))
    flags = np.asarray(result.score.in_cup, dtype=bool)
    if flags.size and flags[-1]:
        outside = np.flatnonzero(~flags)
        out["in the cup"] = int(outside[-1] + 1) if outside.size else 0
    out["end"] = n - 1
    return out


class EpisodeRenderer:
    """Renders ticks of a recorded episode.

    Parameters
    ----------
    width, height : int
        Pixels (<= 640 x 480, MuJoCo's default offscreen buffer).
    sim_config : mapping, optional
        Overrides of ``config/sim.yaml`` (the model drawn: ball, string).
    robot : RobotDescription or mapping, optional
        The arm and its cup (default the shipped one).
    """

    def __init__(self, width: int = 640, height: int = 480, sim_config=None, robot=None):
        if not (16 <= width <= 640 and 16 <= height <= 480):
            raise ValueError(f"width x height: got {width} x {height}; expected 16..640 x 16..480")
        robot = robot_description(robot)
        cfg = load_sim_config(sim_config, robot)
        self.model = build_model(cfg, robot)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._arm = [m.jnt_qposadr[m.joint(n).id] for n in robot.joint_names]
        self._ball = m.jnt_qposadr[m.joint("ball_free").id]
        # lit for the camera: a brighter headlight and a red ball that stands out from arm and cup
        m.vis.headlight.ambient[:] = (0.45, 0.45, 0.45)
        m.vis.headlight.diffuse[:] = (0.75, 0.75, 0.75)
        m.vis.headlight.specular[:] = (0.2, 0.2, 0.2)
        m.geom_rgba[m.geom("ball").id] = (0.85, 0.1, 0.1, 1.0)
        check_offscreen()
        self.renderer = mujoco.Renderer(m, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.azimuth, self.camera.elevation = 120.0, -12.0
        self.camera.distance = 1.8
        self._mujoco = mujoco

    def frame(self, q, ball_pos, lookat=None) -> np.ndarray:
        """One image (height, width, 3) uint8 of the arm at ``q`` (7,) rad with the ball at
        ``ball_pos`` (3,) m; the camera looks at ``lookat`` (3,) m (default: the ball)."""
        d = self.data
        d.qpos[self._arm] = q
        d.qpos[self._ball:self._ball + 3] = ball_pos
        d.qpos[self._ball + 3:self._ball + 7] = (1.0, 0.0, 0.0, 0.0)
        self._mujoco.mj_forward(self.model, d)
        self.camera.lookat[:] = ball_pos if lookat is None else lookat
        self.renderer.update_scene(d, camera=self.camera)
        return self.renderer.render().copy()

    def frames(self, record, ticks: Sequence[int]) -> list[np.ndarray]:
        """Images of the given ticks of ``record`` (an EpisodeRecord), the camera fixed on the
        cup's mean position over the episode."""
        lookat = np.nanmean(record.cup_pos, axis=0) + np.array([0.0, 0.0, -0.15])
        return [self.frame(record.q[i], record.ball_pos[i], lookat) for i in ticks]

    def close(self) -> None:
        self.renderer.close()


def write_gif(frames: Sequence[np.ndarray], path, fps: float) -> Path:
    """An animated GIF (Pillow) of ``frames`` (each (h, w, 3) uint8) at ``fps``."""
    from PIL import Image  # lazy: only GIF writing needs Pillow
    if not frames:
        raise RenderError("no frames to write")
    images = [Image.fromarray(f) for f in frames]
    path = Path(path)
    images[0].save(path, save_all=True, append_images=images[1:],
                   duration=int(round(1000 / fps)), loop=0, optimize=False)
    return path


def write_mp4(frames: Sequence[np.ndarray], path, fps: float) -> Path:
    """An MP4 (H.264 through imageio-ffmpeg's bundled ffmpeg) of ``frames``.

    Raises
    ------
    RenderError
        imageio-ffmpeg is not installed (``pip install imageio-ffmpeg``).
    """
    try:
        import imageio_ffmpeg  # optional: MP4 only
    except ImportError:
        raise RenderError("MP4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
                          "write a GIF instead") from None
    if not frames:
        raise RenderError("no frames to write")
    h, w = frames[0].shape[:2]
    path = Path(path)
    writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=1,
                                         ffmpeg_log_level="error")
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()
    return path


def contact_sheet(images: dict[str, np.ndarray], path, times: Optional[dict] = None) -> Path:
    """The key frames side by side with their names (and times, s) under them, as a PNG."""
    from PIL import Image, ImageDraw  # lazy: only the contact sheet needs Pillow
    if not images:
        raise RenderError("no key frames")
    first = next(iter(images.values()))
    h, w = first.shape[:2]
    label_h = 18
    sheet = Image.new("RGB", (w * len(images), h + label_h), "white")
    draw = ImageDraw.Draw(sheet)
    for i, (name, img) in enumerate(images.items()):
        sheet.paste(Image.fromarray(img), (i * w, 0))
        text = name if not times or name not in times else f"{name}  {times[name]:.3f} s"
        draw.text((i * w + 4, h + 3), text, fill="black")
    path = Path(path)
    sheet.save(path)
    return path


def render_episode(record, out_dir, stem: str, *, fps: float = 25.0, speed: float = 0.5,
                   width: int = 640, height: int = 480, fmt: str = "gif", result=None,
                   renderer: EpisodeRenderer | None = None) -> dict[str, Path]:
    """Render one recorded episode to ``<out_dir>/<stem>.gif`` (or ``.mp4``) and
    ``<stem>_keyframes.png``.

    Parameters
    ----------
    record : EpisodeRecord
        From :func:`ballcup_ros.io.replay.read_episode_record` (recorded q and ball positions).
    out_dir : path
    stem : str
    fps : float
        Frames per second of the video.
    speed : float
        Playback speed relative to real time (0.5: slow motion, twice as long).
    width, height : int
    fmt : {"gif", "mp4"}
    result : EpisodeResult, optional
        Its score, for the key frames.
    renderer : EpisodeRenderer, optional
        Reused across episodes.

    Returns
    -------
    dict
        ``{"video": path, "keyframes": path}`` and ``"key_ticks"``: the key frames' ticks.
    """
    if fmt not in ("gif", "mp4"):
        raise ValueError(f"fmt: got {fmt!r}; expected 'gif' or 'mp4'")
    if not (fps > 0 and speed > 0):
        raise ValueError(f"fps and speed must be > 0, got {fps}, {speed}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    own = renderer is None
    renderer = renderer or EpisodeRenderer(width, height)
    try:
        t = np.asarray(record.t, dtype=float)
        times = np.arange(t[0], t[-1] + 1e-12, speed / fps)
        ticks = np.minimum(np.searchsorted(t, times), len(t) - 1)
        video = renderer.frames(record, ticks)
        path = out_dir / f"{stem}.{fmt}"
        (write_gif if fmt == "gif" else write_mp4)(video, path, fps)
        keys = key_frames(record, result)
        images = dict(zip(keys, renderer.frames(record, list(keys.values()))))
        sheet = contact_sheet(images, out_dir / f"{stem}_keyframes.png",
                              {k: float(t[i]) for k, i in keys.items()})
    finally:
        if own:
            renderer.close()
    return {"video": path, "keyframes": sheet, "key_ticks": keys}
