"""The MuJoCo model of a rollout: the robot compiled from its URDF, the terrain as thin prisms.

Robot. MuJoCo compiles the same URDF file the planner reads (``Robot.urdf_path``),
after three edits of the XML and none of the kinematics or inertias:

* ``<visual>`` and ``<collision>`` elements are removed (their meshes are COLLADA
  files behind ``package://`` URIs, which MuJoCo does not read); the collision
  geometry is then added back from pinocchio's geometry model of the same URDF
  (coal loads the meshes): spheres, boxes and cylinders as themselves, meshes as
  their convex hulls;
* an inertia tensor that is not positive definite (HyQ's 1e-6 kg placeholder
  links) keeps its mass and diagonal, its off-diagonal terms are dropped;
* the root link gets a free joint (the floating base: 6 unactuated DoF).

Every revolute joint gets a torque motor limited to the URDF's ``effort``
(``ctrlrange`` and ``forcerange``); the joint ranges of the URDF are MuJoCo joint
limits. Static links are fused into their parents as MuJoCo does by default.

Contact. A foot is the collision sphere the URDF puts on the foot frame (HyQ:
radius 21.75 mm, Go1: 20 mm); a robot without one gets a sphere of 1 % of its leg
length. The plan puts the foot frame *on* the surface, so every terrain prism sits
one foot radius below its surface along the surface normal: a foot standing where
the plan says touches it. Robot geoms collide only with the terrain (no self
collision); the terrain's friction coefficient is the contact's (the terrain geoms
have the higher ``priority``), elliptic cones, ``condim`` 3.

Terrain. Each convex surface becomes a prism of ``TERRAIN_THICKNESS_M`` along its
normal (a MuJoCo mesh, i.e. its convex hull), so gaps and the space between
stepping stones are empty: a foot placed there finds nothing.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from planner.robot import LEGS, Robot
from planner.terrain import Terrain

TIMESTEP_S = 0.001
"""Physics and control period: 1 kHz."""
TERRAIN_THICKNESS_M = 0.05
"""Thickness of the terrain prisms along the surface normal."""
CONTACT_TIMECONST_S = 0.005
"""MuJoCo ``solref`` time constant of the contacts (5 physics steps: stiff, stable)."""
_ROBOT_CONTYPE, _ROBOT_CONAFFINITY = 2, 1
_TERRAIN_CONTYPE, _TERRAIN_CONAFFINITY = 1, 2
_FALLBACK_FOOT_RADIUS_FRAC = 0.01


@dataclass
class SimModel:
    """A compiled model and the index maps between MuJoCo and pinocchio.

    Attributes:
        model: the ``mujoco.MjModel``.
        foot_geoms: leg -> MuJoCo geom id of the foot sphere.
        foot_radius_m: leg -> radius of the foot sphere.
        robot_geoms: geom ids of every robot geom (feet included).
        terrain_geoms: geom id -> terrain surface id.
        qpos_of_pin: (nq - 7,) MuJoCo qpos index of each pinocchio joint coordinate
            (pinocchio order, after the free flyer).
        dof_of_pin: (nv - 6,) MuJoCo dof index of each pinocchio joint velocity.
        actuator_of_pin: (nv - 6,) MuJoCo actuator index of each pinocchio joint.
        torque_limit_nm: (nv - 6,) URDF effort limits, pinocchio joint order.
    """

    model: mujoco.MjModel
    foot_geoms: dict[str, int]
    foot_radius_m: dict[str, float]
    robot_geoms: np.ndarray
    terrain_geoms: dict[int, str]
    qpos_of_pin: np.ndarray
    dof_of_pin: np.ndarray
    actuator_of_pin: np.ndarray
    torque_limit_nm: np.ndarray


def _urdf_for_mujoco(robot: Robot) -> str:
    root = ET.parse(robot.urdf_path).getroot()
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for elem in link.findall(tag):
                link.remove(elem)
        inertial = link.find("inertial")
        inertia = None if inertial is None else inertial.find("inertia")
        if inertia is None:
            continue
        names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        v = {k: float(inertia.get(k, "0")) for k in names}
        tensor = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                           [v["ixz"], v["iyz"], v["izz"]]])
        if np.linalg.eigvalsh(tensor).min() <= 0.0:
            for k in ("ixx", "iyy", "izz"):
                inertia.set(k, repr(max(v[k], 1e-9)))
            for k in ("ixy", "ixz", "iyz"):
                inertia.set(k, "0")
    return ET.tostring(root, encoding="unicode")


def _quat_wxyz(rotation: np.ndarray) -> list[float]:
    q = pin.Quaternion(rotation)
    return [q.w, q.x, q.y, q.z]


def _joint_bodies(spec: mujoco.MjSpec) -> dict[str, mujoco.MjsBody]:
    """Pinocchio joint name -> the MuJoCo body that joint moves (its URDF child link)."""
    out: dict[str, mujoco.MjsBody] = {}
    for body in spec.bodies:
        for joint in body.joints:
            out[joint.name] = body
    return out


def _add_robot_geoms(spec: mujoco.MjSpec, robot: Robot) -> tuple[dict[str, str], dict[str, float]]:
    """Collision geometry of the URDF (via pinocchio) on the MuJoCo bodies; returns foot geom names, radii."""
    model = robot.model
    geom_model = pin.buildGeomFromUrdf(model, str(robot.urdf_path), pin.COLLISION, package_dirs=[
        str(parent) for parent in robot.urdf_path.parents])
    bodies = _joint_bodies(spec)
    root_body = next(iter(spec.worldbody.bodies))
    foot_frames = {model.getFrameId(robot.foot_frames[leg]): leg for leg in LEGS}
    foot_geom: dict[str, str] = {}
    foot_radius: dict[str, float] = {}
    for i, obj in enumerate(geom_model.geometryObjects):
        joint_name = model.names[obj.parentJoint]
        body = root_body if obj.parentJoint == 1 else bodies.get(joint_name)
        if body is None:
            continue
        geom = obj.geometry
        kind = type(geom).__name__
        placement = obj.placement
        name = f"urdf_{i}_{obj.name}"
        attrs = {"pos": placement.translation.tolist(), "quat": _quat_wxyz(placement.rotation)}
        leg = foot_frames.get(obj.parentFrame)
        if kind == "Sphere":
            g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[geom.radius, 0, 0], **attrs)
            if leg is not None and leg not in foot_geom:
                foot_geom[leg] = name
                foot_radius[leg] = float(geom.radius)
                g.rgba = [0.1, 0.1, 0.1, 1]
        elif kind == "Box":
            g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(map(float, geom.halfSide)),
                              **attrs)
        elif kind == "Cylinder":
            g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                              size=[geom.radius, geom.halfLength, 0], **attrs)
        elif kind == "Capsule":
            g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                              size=[geom.radius, geom.halfLength, 0], **attrs)
        elif hasattr(geom, "vertices") and geom.num_vertices >= 4:
            verts = np.asarray(geom.vertices(), dtype=float)
            mesh_name = f"mesh_{i}"
            spec.add_mesh(name=mesh_name, uservert=verts.ravel().tolist())
            g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name, **attrs)
        else:
            continue
        g.contype, g.conaffinity = _ROBOT_CONTYPE, _ROBOT_CONAFFINITY
        g.condim = 3
        if leg is None:
            g.rgba = [0.55, 0.6, 0.7, 1]
    # feet without a URDF sphere: a small sphere on the foot frame
    for fid, leg in foot_frames.items():
        if leg in foot_geom:
            continue
        frame = model.frames[fid]
        body = bodies[model.names[frame.parentJoint]]
        radius = _FALLBACK_FOOT_RADIUS_FRAC * robot.leg_length_m
        name = f"foot_{leg}"
        g = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[radius, 0, 0],
                          pos=frame.placement.translation.tolist())
        g.contype, g.conaffinity, g.condim = _ROBOT_CONTYPE, _ROBOT_CONAFFINITY, 3
        g.rgba = [0.1, 0.1, 0.1, 1]
        foot_geom[leg] = name
        foot_radius[leg] = radius
    return foot_geom, foot_radius


def _prism(vertices: np.ndarray, normal: np.ndarray, drop_m: float, thickness_m: float) -> np.ndarray:
    top = vertices - drop_m * normal
    bottom = top - thickness_m * normal
    return np.vstack([top, bottom])


def build_model(robot: Robot, terrain: Terrain) -> SimModel:
    """Compile the robot's URDF and the terrain into one MuJoCo model (see the module docstring)."""
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(robot))
    spec.option.timestep = TIMESTEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.gravity = [0.0, 0.0, -9.81]
    root_body = next(iter(spec.worldbody.bodies))
    root_body.add_freejoint(name="floating_base")
    foot_geom, foot_radius = _add_robot_geoms(spec, robot)
    # actuators: one torque motor per pinocchio leg joint, limited by the URDF effort
    model = robot.model
    pin_joints = [model.names[j] for j in range(2, model.njoints)]
    limits = np.asarray(model.effortLimit[6:], dtype=float)
    for j, name in enumerate(pin_joints):
        lim = float(limits[j])
        act = spec.add_actuator(name=f"motor_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gainprm[0] = 1.0
        act.ctrllimited = True
        act.ctrlrange = [-lim, lim]
        act.forcelimited = True
        act.forcerange = [-lim, lim]
    # terrain prisms
    drop = float(np.mean(list(foot_radius.values())))
    terrain_names: dict[str, str] = {}
    for k, surface in enumerate(terrain.surfaces):
        verts = _prism(np.asarray(surface.vertices), np.asarray(surface.normal), drop, TERRAIN_THICKNESS_M)
        mesh_name = f"terrain_mesh_{k}"
        spec.add_mesh(name=mesh_name, uservert=verts.ravel().tolist())
        name = f"terrain_{k}"
        g = spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name)
        g.contype, g.conaffinity = _TERRAIN_CONTYPE, _TERRAIN_CONAFFINITY
        g.condim = 3
        g.priority = 1
        g.friction = [float(surface.friction), 0.005, 0.0001]
        g.solref = [CONTACT_TIMECONST_S, 1.0]
        shade = 0.45 + 0.4 * (k % 2)
        g.rgba = [shade, shade * 0.95, shade * 0.85, 1]
        terrain_names[name] = surface.id
    spec.worldbody.add_light(pos=[0, 0, 4], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    mj = spec.compile()
    foot_ids = {leg: mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, n) for leg, n in foot_geom.items()}
    terrain_ids = {mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, n): s for n, s in terrain_names.items()}
    robot_geoms = np.array([g for g in range(mj.ngeom) if g not in terrain_ids and mj.geom_bodyid[g] != 0])
    qpos_idx, dof_idx, act_idx = [], [], []
    for name in pin_joints:
        jid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise RuntimeError(f"joint {name} of the URDF is missing from the MuJoCo model")
        qpos_idx.append(int(mj.jnt_qposadr[jid]))
        dof_idx.append(int(mj.jnt_dofadr[jid]))
        act_idx.append(mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_ACTUATOR, f"motor_{name}"))
    mass_mj = float(np.sum(mj.body_mass))
    if not math.isclose(mass_mj, robot.mass_kg, rel_tol=1e-6):
        raise RuntimeError(f"MuJoCo compiled a mass of {mass_mj} kg from the URDF, pinocchio {robot.mass_kg} kg")
    return SimModel(model=mj, foot_geoms=foot_ids, foot_radius_m=foot_radius, robot_geoms=robot_geoms,
                    terrain_geoms=terrain_ids, qpos_of_pin=np.array(qpos_idx), dof_of_pin=np.array(dof_idx),
                    actuator_of_pin=np.array(act_idx), torque_limit_nm=limits)
