"""A MuJoCo model drawn in Meshcat: one node per body, each geom a child with a fixed offset.

The scene description (`scene_visuals`) and the per-frame poses (`body_transforms`) are plain
functions of the model and its data, testable without a browser; `MeshcatScene` is the thin shell
that sends them to a Meshcat server on 127.0.0.1.

Meshcat 0.3.2 quirks handled here: `Visualizer.close()` raises AttributeError (we kill the server
process ourselves), the server outlives a SIGTERM'd parent unless the parent exits through Python
(we install a SIGTERM -> `sys.exit` handler), and `vis.wait()` stalls with a real browser (never
called).
"""

from __future__ import annotations

import atexit
import contextlib
import html
import signal
import sys
import threading
import warnings
from typing import Any, NamedTuple

with warnings.catch_warnings():  # meshcat 0.3.2 imports pyzmq's deprecated zmq.eventloop.ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
import mujoco
import numpy as np
from jaxtyping import Float
from matplotlib.patches import Rectangle

__all__ = [
    "BodyVisual",
    "GeomVisual",
    "MeshcatScene",
    "DEFAULT_CAMERA",
    "DEFAULT_TARGET",
    "body_transforms",
    "facing_rotation",
    "geom_geometry",
    "label_png",
    "new_visualizer",
    "scene_visuals",
    "shared_visualizer",
    "stop_visualizer",
]

# MuJoCo's own viewer shows geom groups 0-2 by default; higher groups hold collision proxies.
DEFAULT_GROUPS = (0, 1, 2)
# three.js cylinders run along y, MuJoCo's along z: rotate +90 deg about x.
_CYLINDER_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
# The camera orbits a point between the objects' table spots and the tray (world frame, m) and
# starts in front of it, right and above: the objects and their labels fill the view (orbiting
# the robot's base at 1.7 m left them a few pixels tall).
DEFAULT_TARGET = (0.0, -0.45, 0.05)
DEFAULT_CAMERA = (0.55, -1.2, 0.62)
# A label card: 14 x 4.4 cm (the PNG's 3.2 : 1), 2 mm thick, floating above its object.
LABEL_SIZE = (0.14, 0.04375, 0.002)
LABEL_CLEARANCE = 0.05


class GeomVisual(NamedTuple):
    """One drawable geom: its Meshcat geometry, colour and pose in its body's frame."""

    name: str
    kind: str  # "mesh", "box", "cylinder", "sphere", "capsule", "ellipsoid", "plane"
    geometry: mg.Geometry
    color: int
    opacity: float
    local_transform: Float[np.ndarray, "4 4"]


class BodyVisual(NamedTuple):
    """One Meshcat node per MuJoCo body; ``moving`` is False for bodies welded to the world."""

    body_id: int
    path: str
    moving: bool
    geoms: tuple[GeomVisual, ...]


def _rgba_to_color(rgba: np.ndarray) -> tuple[int, float]:
    r, g, b = (int(round(float(np.clip(c, 0.0, 1.0)) * 255)) for c in rgba[:3])
    return (r << 16) | (g << 8) | b, float(np.clip(rgba[3], 0.0, 1.0))


def _pose_matrix(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    mat = np.eye(4)
    mat[:3, :3] = rot
    mat[:3, 3] = pos
    return mat


def _quat_to_rot(quat_wxyz: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat_wxyz, dtype=np.float64))
    return mat.reshape(3, 3)


def _capsule_mesh(radius: float, half_length: float, *, segments: int = 16) -> mg.Geometry:
    """A capsule along z as a triangle mesh (Meshcat has no capsule primitive)."""
    rings = segments // 2
    theta = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    vertices = []
    # Latitude rings from the top pole to the bottom; the upper hemisphere is shifted up.
    for i in range(rings + 1):
        phi = np.pi * i / rings
        z = radius * np.cos(phi) + (half_length if i <= rings // 2 else -half_length)
        r = radius * np.sin(phi)
        for t in theta:
            vertices.append((r * np.cos(t), r * np.sin(t), z))
        if i == rings // 2:  # duplicate the equator for the lower half: the cylinder wall
            for t in theta:
                vertices.append((r * np.cos(t), r * np.sin(t), -half_length))
    n_rows = len(vertices) // segments
    faces = []
    for row in range(n_rows - 1):
        for k in range(segments):
            a = row * segments + k
            b = row * segments + (k + 1) % segments
            c = a + segments
            d = b + segments
            faces.append((a, c, b))
            faces.append((b, c, d))
    return mg.TriangularMeshGeometry(np.array(vertices), np.array(faces))


def geom_geometry(model: mujoco.MjModel, geom_id: int) -> tuple[str, mg.Geometry, np.ndarray] | None:
    """Meshcat geometry of one MuJoCo geom.

    Args:
        model: the compiled model.
        geom_id: index of the geom.

    Returns:
        ``(kind, geometry, extra)`` where ``extra`` is a 4x4 offset applied after the geom's own
        pose (the cylinder's axis swap), or None for types not drawn (height fields, SDFs).
    """
    gtype = int(model.geom_type[geom_id])
    size = np.asarray(model.geom_size[geom_id], dtype=np.float64)
    if gtype == mujoco.mjtGeom.mjGEOM_MESH:
        mesh_id = int(model.geom_dataid[geom_id])
        v0, nv = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
        f0, nf = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
        vertices = np.asarray(model.mesh_vert[v0:v0 + nv])
        faces = np.asarray(model.mesh_face[f0:f0 + nf])  # indices are local to the mesh
        return "mesh", mg.TriangularMeshGeometry(vertices, faces), np.eye(4)
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        return "box", mg.Box((2.0 * size).tolist()), np.eye(4)
    if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return "cylinder", mg.Cylinder(2.0 * size[1], size[0]), _CYLINDER_TO_Z.copy()
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return "sphere", mg.Sphere(size[0]), np.eye(4)
    if gtype == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return "ellipsoid", mg.Ellipsoid(size.tolist()), np.eye(4)
    if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return "capsule", _capsule_mesh(size[0], size[1]), np.eye(4)
    if gtype == mujoco.mjtGeom.mjGEOM_PLANE:
        # An infinite plane (size 0) is drawn as a 4 m square slab just under z = 0.
        half_x = size[0] if size[0] > 0 else 2.0
        half_y = size[1] if size[1] > 0 else 2.0
        offset = np.eye(4)
        offset[2, 3] = -0.0005
        return "plane", mg.Box([2.0 * half_x, 2.0 * half_y, 0.001]), offset
    return None


_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0])


def _geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """MuJoCo's colour rule: a geom rgba other than the default wins over its material's."""
    rgba = np.asarray(model.geom_rgba[geom_id])
    mat_id = int(model.geom_matid[geom_id])
    if mat_id >= 0 and np.allclose(rgba, _DEFAULT_GEOM_RGBA):
        return np.asarray(model.mat_rgba[mat_id])
    return rgba


def _node_name(name: str, prefix: str, index: int) -> str:
    # "/" separates Meshcat paths; attached sub-models prefix names with "hand/".
    return name.replace("/", ".") if name else f"{prefix}_{index}"


def scene_visuals(model: mujoco.MjModel, *, groups: tuple[int, ...] = DEFAULT_GROUPS,
                  root: str = "bodies") -> tuple[BodyVisual, ...]:
    """Describe every body that has something to draw.

    Args:
        model: the compiled MuJoCo model.
        groups: geom groups to draw (MuJoCo's viewer default: 0, 1, 2).
        root: Meshcat path under which the body nodes live.

    Returns:
        One `BodyVisual` per body with at least one drawable geom, in body order.
    """
    per_body: dict[int, list[GeomVisual]] = {}
    for geom_id in range(model.ngeom):
        if int(model.geom_group[geom_id]) not in groups:
            continue
        rgba = _geom_rgba(model, geom_id)
        if rgba[3] <= 0.0:
            continue
        described = geom_geometry(model, geom_id)
        if described is None:
            continue
        kind, geometry, extra = described
        color, opacity = _rgba_to_color(rgba)
        local = _pose_matrix(model.geom_pos[geom_id], _quat_to_rot(model.geom_quat[geom_id])) @ extra
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom_id) or ""
        per_body.setdefault(int(model.geom_bodyid[geom_id]), []).append(
            GeomVisual(_node_name(name, "geom", geom_id), kind, geometry, color, opacity, local))
    bodies = []
    for body_id in sorted(per_body):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body_id) or ""
        path = f"{root}/{_node_name(name, 'body', body_id) if body_id else 'world'}"
        moving = body_id != 0 and int(model.body_weldid[body_id]) != 0
        bodies.append(BodyVisual(body_id, path, moving, tuple(per_body[body_id])))
    return tuple(bodies)


def body_transforms(data: mujoco.MjData, body_ids: np.ndarray) -> Float[np.ndarray, "B 4 4"]:
    """World poses [[xmat, xpos], [0, 0, 0, 1]] of the given bodies (after mj_kinematics)."""
    ids = np.asarray(body_ids, dtype=int)
    out = np.zeros((len(ids), 4, 4))
    out[:, :3, :3] = data.xmat[ids].reshape(-1, 3, 3)
    out[:, :3, 3] = data.xpos[ids]
    out[:, 3, 3] = 1.0
    return out


def label_png(text: str) -> bytes:
    """A 160 x 50 px white card with ``text`` in dark bold letters (a label's texture)."""
    from workbench._plots import new_figure, png_bytes

    fig = new_figure(width=1.6, height=0.5, dpi=100)
    fig.patch.set_facecolor("#ffffff")
    fig.text(0.5, 0.5, text, ha="center", va="center", fontsize=17, fontweight="bold",
             color="#1a1a1a")
    border = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    border.set_axis_off()
    border.add_patch(Rectangle((0.01, 0.02), 0.98, 0.96, fill=False, lw=3, ec="#1a1a1a",
                               transform=border.transAxes))
    return png_bytes(fig)


def facing_rotation(position: Float[np.ndarray, "3"],
                    camera: Float[np.ndarray, "3"]) -> Float[np.ndarray, "3 3"]:
    """Rotation of a label card at ``position``: upright (its local y along world z), its face
    (local +z) turned horizontally toward ``camera``."""
    toward = np.asarray(camera, dtype=np.float64) - np.asarray(position, dtype=np.float64)
    toward[2] = 0.0
    norm = float(np.linalg.norm(toward))
    face = toward / norm if norm > 1e-9 else np.array([0.0, -1.0, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    return np.column_stack([np.cross(up, face), up, face])


_shared: dict[str, Any] = {}
_shared_lock = threading.Lock()


def _exit_on_sigterm(signum: int, frame: Any) -> None:
    # Leaving through sys.exit runs atexit, which kills Meshcat's server subprocess.
    sys.exit(128 + signum)


def _install_sigterm_handler() -> None:
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
        signal.signal(signal.SIGTERM, _exit_on_sigterm)


def stop_visualizer(vis: meshcat.Visualizer) -> None:
    """Stop a Visualizer's server subprocess (``Visualizer.close()`` raises in meshcat 0.3.2)."""
    proc = getattr(vis.window, "server_proc", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait(timeout=5)
    with contextlib.suppress(AttributeError, Exception):
        vis.window.zmq_socket.close(linger=0)
    with _shared_lock:
        if _shared.get("vis") is vis:
            _shared.clear()


def new_visualizer() -> meshcat.Visualizer:
    """A Meshcat visualizer with its own server on 127.0.0.1, stopped when the process exits."""
    _install_sigterm_handler()
    with contextlib.redirect_stdout(None):  # meshcat prints its URL
        vis = meshcat.Visualizer()
    atexit.register(stop_visualizer, vis)
    return vis


def shared_visualizer() -> meshcat.Visualizer:
    """The process's shared Meshcat visualizer (server on 127.0.0.1), started on first use."""
    with _shared_lock:
        vis = _shared.get("vis")
        proc = getattr(vis.window, "server_proc", None) if vis is not None else None
        if vis is None or (proc is not None and proc.poll() is not None):
            vis = new_visualizer()
            _shared["vis"] = vis
        return vis


def _body_top(model: mujoco.MjModel, body_id: int) -> float:
    """Highest point (m, body frame z) of a body's geoms (their bounding boxes, geoms upright
    as the scene's are)."""
    tops = [float(model.geom_pos[g][2] + model.geom_aabb[g][2] + model.geom_aabb[g][5])
            for g in range(model.ngeom) if int(model.geom_bodyid[g]) == body_id]
    return max(tops or [0.0])


class MeshcatScene:
    """A MuJoCo model mirrored in Meshcat; call `show` with new joint positions to move it.

    Args:
        model: the compiled MuJoCo model (e.g. `build_jaco_model(scene=True)`).
        visualizer: a Meshcat Visualizer, or any object with its ``__getitem__`` /
            ``set_object`` / ``set_transform`` interface; default the process's shared one.
        root: Meshcat path of this scene (a second scene in the same viewer uses another).
        groups: geom groups to draw.
    """

    def __init__(self, model: mujoco.MjModel, *, visualizer: Any = None, root: str = "imfo",
                 groups: tuple[int, ...] = DEFAULT_GROUPS) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.visualizer = visualizer if visualizer is not None else shared_visualizer()
        self.root = root
        self.bodies = scene_visuals(model, groups=groups)
        self._moving = tuple(b for b in self.bodies if b.moving)
        self._moving_ids = np.array([b.body_id for b in self._moving], dtype=int)
        self._lock = threading.Lock()  # zmq REQ sockets are not thread-safe
        self.frames_sent = 0
        self.camera = DEFAULT_CAMERA
        self.labels: dict[str, str] = {}
        self.overlays: set[str] = set()
        self._draw()

    def _node(self, path: str) -> Any:
        return self.visualizer[f"{self.root}/{path}"]

    def _draw(self) -> None:
        with self._lock:
            self.visualizer[self.root].delete()
            for body in self.bodies:
                for geom in body.geoms:
                    node = self._node(f"{body.path}/{geom.name}")
                    node.set_object(geom.geometry, mg.MeshPhongMaterial(
                        color=geom.color, opacity=geom.opacity))
                    node.set_transform(geom.local_transform)
            # Grid and axes would poke through the table; the table is the ground here.
            for hidden in ("/Grid", "/Axes"):
                self.visualizer[hidden].set_property("visible", False)
        self.set_camera()
        mujoco.mj_kinematics(self.model, self.data)
        self._send(all_bodies=True)

    def _send(self, *, all_bodies: bool) -> None:
        bodies = self.bodies if all_bodies else self._moving
        ids = np.array([b.body_id for b in bodies], dtype=int)
        poses = body_transforms(self.data, ids)
        with self._lock:
            for body, pose in zip(bodies, poses, strict=True):
                self._node(body.path).set_transform(pose)
            self.frames_sent += 1

    def body_path(self, name: str) -> str:
        """The Meshcat path (under this scene's root) of the body called ``name``."""
        body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        for body in self.bodies:
            if body.body_id == body_id and body_id >= 0:
                return body.path
        raise ValueError(f"body: {name!r} is not a drawn body of the model")

    def label_bodies(self, labels: dict[str, str]) -> None:
        """Float a card with each text above its body; it moves with the body."""
        with_png = {name: label_png(text) for name, text in labels.items()}
        mujoco.mj_kinematics(self.model, self.data)
        with self._lock:
            for name, png in with_png.items():
                body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
                path = self.body_path(name)
                top = _body_top(self.model, body_id)
                local = np.eye(4)
                world_rot = facing_rotation(self.data.xpos[body_id], np.asarray(self.camera))
                local[:3, :3] = self.data.xmat[body_id].reshape(3, 3).T @ world_rot
                local[2, 3] = top + LABEL_CLEARANCE
                node = self._node(f"{path}/label")
                node.set_object(mg.Box(list(LABEL_SIZE)), mg.MeshBasicMaterial(
                    map=mg.ImageTexture(image=mg.PngImage(png))))
                node.set_transform(local)
                self.labels[name] = labels[name]

    def show_path(self, key: str, points: Float[np.ndarray, "T 3"], *, color: int,
                  linewidth: float = 3.0) -> None:
        """Draw a polyline through ``points`` (world frame, m) as overlay ``key``."""
        points = np.asarray(points, dtype=np.float32)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
            raise ValueError(f"points: shape {points.shape} is not (T, 3) with T >= 2")
        with self._lock:
            self.visualizer[f"{self.root}/overlays/{key}"].set_object(mg.Line(
                mg.PointsGeometry(points.T), mg.LineBasicMaterial(color=color,
                                                                  linewidth=linewidth)))
            self.overlays.add(key)

    def show_marker(self, key: str, position: Float[np.ndarray, "3"], *, color: int,
                    radius: float = 0.045, opacity: float = 0.45) -> None:
        """A flat translucent disc at ``position`` (e.g. where an object was demonstrated)."""
        pose = _CYLINDER_TO_Z.copy()
        pose[:3, 3] = np.asarray(position, dtype=np.float64) + np.array([0.0, 0.0, 0.002])
        with self._lock:
            node = self.visualizer[f"{self.root}/overlays/{key}"]
            node.set_object(mg.Cylinder(0.004, radius),
                            mg.MeshPhongMaterial(color=color, opacity=opacity, transparent=True))
            node.set_transform(pose)
            self.overlays.add(key)

    def clear_overlay(self, key: str) -> None:
        """Remove overlay ``key`` (a path or marker); nothing if there is none."""
        with self._lock:
            if key in self.overlays:
                self.visualizer[f"{self.root}/overlays/{key}"].delete()
                self.overlays.discard(key)

    def show(self, qpos: Float[np.ndarray, " nq"]) -> None:
        """Pose the model at ``qpos`` (full MuJoCo qpos) and update the moving bodies."""
        qpos = np.asarray(qpos, dtype=np.float64)
        if qpos.shape != (self.model.nq,):
            raise ValueError(f"qpos: shape {qpos.shape} is not ({self.model.nq},)")
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        self._send(all_bodies=False)

    def animation_html(self, qposes: Float[np.ndarray, "F nq"], *,
                       times: Float[np.ndarray, " F"], fps: float) -> str:
        """A self-contained HTML page (Meshcat's ``static_html``) that plays ``qposes``.

        Every frame's moving-body poses become a Meshcat animation (``Animation`` /
        ``set_animation``, not played in the live view), which the page carries with the scene:
        it opens with no server and plays from Meshcat's own animation controls.

        Args:
            qposes: one full MuJoCo qpos per frame.
            times: each frame's time from the start (s, increasing); it is keyed at the
                nearest tick of the animation clock.
            fps: the animation clock's ticks per second.

        Returns:
            The HTML text.
        """
        from meshcat.animation import Animation

        qposes = np.asarray(qposes, dtype=np.float64)
        if qposes.ndim != 2 or qposes.shape[1] != self.model.nq or len(qposes) < 2:
            raise ValueError(f"qposes: shape {qposes.shape} is not (F, {self.model.nq}) with "
                             "F >= 2")
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps: {fps!r} is not a positive number")
        ticks = np.rint(np.asarray(times, dtype=np.float64) * fps).astype(int)
        if ticks.shape != (len(qposes),) or np.any(np.diff(ticks) <= 0):
            raise ValueError(f"times: {len(ticks)} times for {len(qposes)} frames, or two on "
                             f"one tick of 1/{fps:g} s")
        animation = Animation(default_framerate=float(fps))
        data = mujoco.MjData(self.model)
        with self._lock:
            for tick, qpos in zip(ticks, qposes, strict=True):
                data.qpos[:] = qpos
                mujoco.mj_kinematics(self.model, data)
                poses = body_transforms(data, self._moving_ids)
                with animation.at_frame(self.visualizer, int(tick)) as frame:
                    for body, pose in zip(self._moving, poses, strict=True):
                        frame[f"{self.root}/{body.path}"].set_transform(pose)
            self.visualizer.set_animation(animation, play=False)
            return str(self.visualizer.static_html())

    def set_camera(self, *, position: tuple[float, float, float] = DEFAULT_CAMERA,
                   target: tuple[float, float, float] = DEFAULT_TARGET) -> None:
        """Place the default camera at ``position``, orbiting ``target`` (world frame, z up, m).

        Meshcat's orbit controls turn about the origin of ``/Cameras/default``: that group is
        moved to ``target`` and the camera object, in its y-up frame under ``rotated``, is set
        at ``position - target``.
        """
        self.camera = tuple(float(v) for v in position)
        x, y, z = (float(p) - float(t) for p, t in zip(position, target, strict=True))
        pose = np.eye(4)
        pose[:3, 3] = [float(v) for v in target]
        with self._lock:
            self.visualizer["/Cameras/default"].set_transform(pose)
            self.visualizer["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    def url(self) -> str:
        """The viewer's URL (127.0.0.1)."""
        return str(self.visualizer.url())

    def iframe_html(self, *, height: int = 420, static: bool = False) -> str:
        """HTML of an iframe showing the scene: live (follows `show`) or a static snapshot.

        The iframe is a block of exactly ``height`` px (an inline iframe sits on the text
        baseline and overflows its box by a few px: an inner scrollbar).
        """
        if static:
            source = f'srcdoc="{html.escape(self.visualizer.static_html(), quote=True)}"'
        else:
            source = f'src="{html.escape(self.url(), quote=True)}"'
        return (f'<div class="imfo-meshcat" style="height:{height}px;width:100%;'
                f'overflow:hidden;line-height:0">'
                f'<iframe {source} style="display:block;width:100%;height:{height}px;'
                f'border:none"></iframe></div>')
