"""The scene as a 3D viewer draws it (Foxglove, RViz), read from the MuJoCo state of a
:class:`~ballcup_ros.sim.simulator.BallCupSim`. No ROS here: the ``sim`` node fills its
``/tf``, ``/tf_static`` and ``/scene/markers`` messages from these numbers.

* Frames: every link of the URDF (MuJoCo keeps them all as bodies of the same names, fixed ones
  too: ``fusestatic="false"``), the cup (``cup``: the cup body, origin at the string anchor
  on the outer bottom, z out of the opening) and its rim (``cup_rim``: the rim centre site).
  Each is a pose in ``world`` (a flat tree: every frame's parent is ``world``), exactly
  MuJoCo's ``xpos``/``xquat`` (``site_xpos``/``site_xmat`` for the rim). The links fixed to the
  world (the mount of ``base_link``) are :attr:`Scene.static_frames`, the rest
  :attr:`Scene.frames`.
* Markers: the cup (a cylinder, centred half its height above the anchor), the ball (a sphere
  of the configured radius), the string (anchor to ball centre) and the arm (a polyline
  through the link origins, base to flange, then the anchor), all in ``world``.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np

__all__ = ["Scene", "WORLD", "urdf_link_names"]

WORLD = "world"


def urdf_link_names(urdf_path) -> list[str]:
    """The ``<link>`` names of a URDF file, in document order."""
    return [link.get("name") for link in ET.parse(urdf_path).getroot().findall("link")]


def _xyzw(wxyz) -> np.ndarray:
    """MuJoCo's (w, x, y, z) quaternions (..., 4) -> ROS's (x, y, z, w)."""
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


class Scene:
    """Frames and marker geometry of a simulator's current state.

    Parameters
    ----------
    sim : BallCupSim
        Read, never changed (its kinematics are brought up to date, as reading its cup pose does).

    Attributes
    ----------
    static_frames : list of str
        Links fixed to the world (no joint between them and it): ``base_link`` on the shipped arm.
    frames : list of str
        Every other URDF link, then ``cup`` and ``cup_rim``: the moving frames, in this order.
    links : list of str
        Every URDF link but ``world``, in the URDF's order.
    ball_radius : float
        m, the ball geom's (``ball.radius``).
    """

    def __init__(self, sim):
        self.sim = sim
        m = sim.model
        self.links = [n for n in urdf_link_names(sim.robot.urdf_path) if n != WORLD]
        ids = {}
        for name in self.links:
            body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            if body < 0:
                raise ValueError(f"URDF link {name!r} is no body of the MuJoCo model")
            ids[name] = body
        fixed = {0: True}                       # the world body
        for b in range(1, m.nbody):             # parents come before children in MuJoCo
            fixed[b] = m.body_jntnum[b] == 0 and fixed[int(m.body_parentid[b])]
        self.static_frames = [n for n in self.links if fixed[ids[n]]]
        moving = [n for n in self.links if not fixed[ids[n]]]
        self.frames = [*moving, "cup", "cup_rim"]
        self._static_ids = np.array([ids[n] for n in self.static_frames], dtype=int)
        self._body_ids = np.array([ids[n] for n in moving] + [m.body("cup").id], dtype=int)
        self._rim = m.site("cup_rim").id
        self._anchor = m.site("cup_anchor").id
        self._ball = m.body("ball").id
        self._chain = np.array(self._kinematic_chain(m, ids), dtype=int)
        self.ball_radius = float(m.geom_size[m.geom("ball").id, 0])
        cup = sim.cup_geometry
        self.cup_radius, self.cup_height = float(cup.outer_radius), float(cup.height)

    @staticmethod
    def _kinematic_chain(m, ids) -> list[int]:
        """Bodies from the first link below the world to the cup's parent (the flange)."""
        chain, b = [], int(m.body_parentid[m.body("cup").id])
        while b != 0:
            chain.append(b)
            b = int(m.body_parentid[b])
        return [b for b in reversed(chain) if b in ids.values()]

    def _current(self):
        self.sim._update_kinematics()           # after a reset or set_ball: recompute (read only)
        return self.sim.data

    # -- frames -------------------------------------------------------------------------
    def static_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (k, 3) m and quaternions (k, 4) (x, y, z, w) of :attr:`static_frames`."""
        d = self._current()
        return d.xpos[self._static_ids].copy(), _xyzw(d.xquat[self._static_ids])

    def frame_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 3) m and quaternions (n, 4) (x, y, z, w) of :attr:`frames`, world."""
        d = self._current()
        pos = np.empty((len(self.frames), 3))
        quat = np.empty((len(self.frames), 4))
        nb = len(self._body_ids)
        pos[:nb] = d.xpos[self._body_ids]
        quat[:nb] = _xyzw(d.xquat[self._body_ids])
        pos[nb] = d.site_xpos[self._rim]
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, d.site_xmat[self._rim])
        quat[nb] = _xyzw(q)
        return pos, quat

    # -- markers ------------------------------------------------------------------------
    def markers(self) -> dict[str, np.ndarray]:
        """The marker geometry, world frame:

        ``ball`` (3,) centre; ``anchor`` (3,) where the string is tied; ``cup_pos`` (3,) the
        cylinder's centre (anchor + height/2 along the cup axis) and ``cup_quat`` (4,)
        (x, y, z, w) the cup's orientation; ``arm`` (k, 3) the link origins from the
        first link below the world (``base_link``) to the flange, then the anchor."""
        d = self._current()
        cup_quat = _xyzw(d.xquat[self._body_ids[-1]])
        anchor = d.site_xpos[self._anchor].copy()
        axis = d.site_xmat[self._anchor, 2::3]
        arm = np.concatenate([d.xpos[self._chain], anchor[None]])
        return {"ball": d.xpos[self._ball].copy(), "anchor": anchor,
                "cup_pos": anchor + axis * (self.cup_height / 2), "cup_quat": cup_quat, "arm": arm}
