"""Meshcat scene building from MuJoCo models, checked without a browser."""

from __future__ import annotations

import base64
import os
import re
import signal
import subprocess
import sys
import time

import mujoco
import numpy as np
import pytest
import umsgpack

from workbench.meshcat_scene import (
    MeshcatScene,
    body_transforms,
    mg,  # meshcat.geometry, imported without its warning
    scene_visuals,
    shared_visualizer,
    stop_visualizer,
)

TOY_XML = """
<mujoco>
  <asset>
    <mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>
    <material name="red" rgba="1 0 0 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1"/>
    <body name="table" pos="0 0 0.3"><geom name="top" type="box" size="0.5 0.4 0.02"
        rgba="0.6 0.4 0.2 1"/></body>
    <body name="arm" pos="0 0 0.5" quat="0.9 0.1 0.3 0.2">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <geom name="link" type="cylinder" size="0.05 0.2" pos="0.01 0.02 0.03" material="red"/>
      <body name="hand/tip" pos="0.3 0 0">
        <joint name="j2" type="hinge" axis="0 1 0"/>
        <geom name="ball" type="sphere" size="0.04" material="red" rgba="0 0 1 0.5"/>
        <geom name="pill" type="capsule" size="0.02 0.1" quat="0.7 0.7 0 0"/>
        <geom name="tet" type="mesh" mesh="tet" pos="0.05 0 0"/>
        <geom name="proxy" type="box" size="0.1 0.1 0.1" group="3"/>
        <geom name="ghost" type="box" size="0.1 0.1 0.1" rgba="1 1 1 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def toy_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(TOY_XML)


def _geom_world(model, data, name):
    geom = model.geom(name)
    pose = np.eye(4)
    pose[:3, :3] = data.geom_xmat[geom.id].reshape(3, 3)
    pose[:3, 3] = data.geom_xpos[geom.id]
    return pose


def test_toy_scene_has_one_node_per_drawn_body_and_maps_each_geom_type(toy_model):
    bodies = {b.path: b for b in scene_visuals(toy_model)}
    assert list(bodies) == ["bodies/world", "bodies/table", "bodies/arm", "bodies/hand.tip"]
    assert [b.moving for b in bodies.values()] == [False, False, True, True]
    kinds = {g.name: (g.kind, type(g.geometry)) for b in bodies.values() for g in b.geoms}
    # Group-3 proxies and fully transparent geoms are not drawn.
    assert kinds == {
        "floor": ("plane", mg.Box), "top": ("box", mg.Box), "link": ("cylinder", mg.Cylinder),
        "ball": ("sphere", mg.Sphere), "pill": ("capsule", mg.TriangularMeshGeometry),
        "tet": ("mesh", mg.TriangularMeshGeometry),
    }
    top = bodies["bodies/table"].geoms[0]
    assert top.geometry.lengths == pytest.approx([1.0, 0.8, 0.04])
    link = bodies["bodies/arm"].geoms[0]
    assert link.geometry.height == pytest.approx(0.4) and link.geometry.radiusTop == pytest.approx(0.05)


def test_mesh_vertices_and_faces_are_sliced_for_that_mesh(toy_model):
    tet = next(g for b in scene_visuals(toy_model) for g in b.geoms if g.name == "tet")
    mesh = toy_model.mesh("tet")
    assert tet.geometry.vertices.shape == (int(mesh.vertnum[0]), 3)
    assert tet.geometry.faces.shape == (int(mesh.facenum[0]), 3)
    assert int(tet.geometry.faces.max()) == int(mesh.vertnum[0]) - 1


def test_colours_follow_mujoco_rule_geom_rgba_beats_material(toy_model):
    geoms = {g.name: g for b in scene_visuals(toy_model) for g in b.geoms}
    assert geoms["link"].color == 0xFF0000 and geoms["link"].opacity == 1.0  # material
    assert geoms["ball"].color == 0x0000FF and geoms["ball"].opacity == 0.5  # own rgba wins
    assert geoms["top"].color == (153 << 16) | (102 << 8) | 51
    assert geoms["pill"].color == 0x808080  # MuJoCo's default grey


def test_body_pose_times_local_offset_gives_mujoco_geom_pose(toy_model):
    data = mujoco.MjData(toy_model)
    data.qpos[:] = [0.7, -0.4]
    mujoco.mj_kinematics(toy_model, data)
    bodies = scene_visuals(toy_model)
    poses = body_transforms(data, np.array([b.body_id for b in bodies]))
    swap = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    for body, pose in zip(bodies, poses, strict=True):
        for geom in body.geoms:
            expected = _geom_world(toy_model, data, geom.name)
            if geom.kind == "cylinder":
                expected = expected @ swap  # three.js cylinders run along y
            if geom.kind == "plane":
                expected[2, 3] -= 0.0005
            np.testing.assert_allclose(pose @ geom.local_transform, expected, atol=1e-9)


def test_capsule_mesh_spans_its_length_and_radius(toy_model):
    pill = next(g for b in scene_visuals(toy_model) for g in b.geoms if g.name == "pill")
    verts = pill.geometry.vertices
    assert verts[:, 2].min() == pytest.approx(-0.12, abs=1e-6)
    assert verts[:, 2].max() == pytest.approx(0.12, abs=1e-6)
    assert np.hypot(verts[:, 0], verts[:, 1]).max() == pytest.approx(0.02, abs=1e-6)
    assert int(pill.geometry.faces.max()) < len(verts)


def test_jaco_scene_draws_arm_meshes_hand_and_all_objects(jaco_scene_model):
    bodies = {b.path.removeprefix("bodies/"): b for b in scene_visuals(jaco_scene_model)}
    for name in ("b_base", "b_1", "b_2", "b_3", "b_4", "b_5", "b_6", "hand.hand",
                 "table", "tray", "cup_1", "cup_2", "bowl"):
        assert name in bodies, name
    n_mesh_geoms = int(np.sum(jaco_scene_model.geom_type == mujoco.mjtGeom.mjGEOM_MESH))
    drawn_meshes = sum(g.kind == "mesh" for b in bodies.values() for g in b.geoms)
    assert drawn_meshes == n_mesh_geoms >= 10
    assert not bodies["table"].moving and bodies["b_3"].moving and bodies["cup_1"].moving
    # The ceramic cups are not drawn in the arm's dark grey.
    assert bodies["cup_1"].geoms[0].color != bodies["b_2"].geoms[0].color


def test_scene_show_sends_only_moving_bodies_at_forward_kinematics(toy_model, recording_visualizer):
    scene = MeshcatScene(toy_model, visualizer=recording_visualizer, root="t")
    n_geoms = sum(len(b.geoms) for b in scene.bodies)
    assert len(recording_visualizer.calls("set_object")) == n_geoms
    assert recording_visualizer.calls("delete") == [("/t", None)]
    recording_visualizer.log.clear()
    qpos = np.array([1.1, 0.3])
    scene.show(qpos)
    sent = dict(recording_visualizer.calls("set_transform"))
    assert set(sent) == {"/t/bodies/arm", "/t/bodies/hand.tip"}
    data = mujoco.MjData(toy_model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(toy_model, data)
    tip = toy_model.body("hand/tip").id
    np.testing.assert_allclose(sent["/t/bodies/hand.tip"][:3, 3], data.xpos[tip])
    np.testing.assert_allclose(sent["/t/bodies/hand.tip"][:3, :3], data.xmat[tip].reshape(3, 3))
    with pytest.raises(ValueError, match=r"qpos: shape \(3,\) is not \(2,\)"):
        scene.show(np.zeros(3))


def test_iframe_html_live_points_at_server_and_static_escapes_snapshot(toy_model,
                                                                        recording_visualizer):
    scene = MeshcatScene(toy_model, visualizer=recording_visualizer)
    assert 'src="http://127.0.0.1:7000/static/"' in scene.iframe_html()
    static = scene.iframe_html(static=True)
    assert "srcdoc=" in static and "&quot;scene&quot; &amp; more" in static


def test_real_meshcat_server_on_loopback_holds_the_scene(toy_model):
    vis = shared_visualizer()
    try:
        assert vis.url().startswith("http://127.0.0.1:")
        assert shared_visualizer() is vis
        scene = MeshcatScene(toy_model, visualizer=vis, root="toy")
        scene.show(np.array([0.5, 0.5]))
        commands = _static_commands(vis.static_html())
        objects = {c["path"] for c in commands if c["type"] == "set_object"}
        assert {"/meshcat/toy/bodies/hand.tip/tet", "/meshcat/toy/bodies/arm/link"} <= objects
        transforms = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T
                      for c in commands if c["type"] == "set_transform"}
        data = mujoco.MjData(toy_model)
        data.qpos[:] = [0.5, 0.5]
        mujoco.mj_kinematics(toy_model, data)
        np.testing.assert_allclose(transforms["/meshcat/toy/bodies/hand.tip"][:3, 3],
                                   data.xpos[toy_model.body("hand/tip").id], atol=1e-6)
    finally:
        stop_visualizer(vis)
    assert vis.window.server_proc.poll() is not None
    assert shared_visualizer() is not vis
    stop_visualizer(shared_visualizer())


def test_meshcat_server_dies_with_a_sigtermed_parent():
    code = (
        "import sys, time\n"
        "from workbench.meshcat_scene import shared_visualizer\n"
        "vis = shared_visualizer()\n"
        "print(vis.window.server_proc.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    server_pid = int(parent.stdout.readline())
    parent.send_signal(signal.SIGTERM)
    assert parent.wait(timeout=10) == 128 + signal.SIGTERM
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            os.kill(server_pid, 0)
        except ProcessLookupError:
            break
        # A zombie still answers kill(0); reaped or gone both mean it is dead.
        if _is_zombie(server_pid):
            break
        time.sleep(0.05)
    else:
        os.kill(server_pid, signal.SIGKILL)
        pytest.fail("meshcat server survived its SIGTERM'd parent")


def _static_commands(page: str) -> list[dict]:
    """Decode the msgpack drawing commands that meshcat embeds in its static page."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page)
    return [umsgpack.unpackb(base64.b64decode(blob)) for blob in blobs]


def _is_zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] == "Z"
    except FileNotFoundError:
        return True


def test_facing_rotation_stands_a_card_upright_toward_the_camera():
    from workbench.meshcat_scene import facing_rotation

    rot = facing_rotation(np.array([0.3, -0.6, 0.0]), np.array([0.3, -1.6, 0.9]))
    np.testing.assert_allclose(rot @ [0, 1, 0], [0, 0, 1], atol=1e-12)  # text up is world up
    np.testing.assert_allclose(rot @ [0, 0, 1], [0, -1, 0], atol=1e-12)  # face toward camera
    np.testing.assert_allclose(rot @ [1, 0, 0], [1, 0, 0], atol=1e-12)  # reads left to right
    assert np.linalg.det(rot) == pytest.approx(1.0)


def test_labels_float_above_their_objects_and_ride_with_them(jaco_scene_model,
                                                            recording_visualizer):
    from workbench.meshcat_scene import LABEL_CLEARANCE, MeshcatScene, label_png

    scene = MeshcatScene(jaco_scene_model, visualizer=recording_visualizer)
    scene.label_bodies({"cup_1": "cup 1"})
    path = f"/imfo/{scene.body_path('cup_1')}/label"  # a child of the body node: it moves with it
    ((_geometry, material),) = [p for k, p in recording_visualizer.calls("set_object")
                                if k == path]
    assert material.map.image.data == label_png("cup 1") and material.map.image.data[:4] == b"\x89PNG"
    (local,) = [m for k, m in recording_visualizer.calls("set_transform") if k == path]
    top = max(jaco_scene_model.geom_pos[g][2] + jaco_scene_model.geom_aabb[g][2]
              + jaco_scene_model.geom_aabb[g][5] for g in range(jaco_scene_model.ngeom)
              if jaco_scene_model.geom_bodyid[g] == jaco_scene_model.body("cup_1").id)
    assert local[2, 3] == pytest.approx(top + LABEL_CLEARANCE)
    with pytest.raises(ValueError, match="body: 'mug' is not a drawn body"):
        scene.body_path("mug")


def test_paths_and_markers_are_overlays_that_can_be_cleared(jaco_scene_model,
                                                           recording_visualizer):
    from workbench.meshcat_scene import MeshcatScene

    scene = MeshcatScene(jaco_scene_model, visualizer=recording_visualizer)
    points = np.column_stack([np.linspace(0, 1, 5), np.zeros(5), np.ones(5)])
    scene.show_path("human", points, color=0xFF7F0E)
    ((line, _material),) = [p for k, p in recording_visualizer.calls("set_object")
                            if k == "/imfo/overlays/human"]
    np.testing.assert_allclose(line.geometry.position, points.T.astype(np.float32))
    scene.show_marker("spot", np.array([0.28, -0.58, 0.0]), color=0x888888)
    assert scene.overlays == {"human", "spot"}
    scene.clear_overlay("human")
    assert ("delete", "/imfo/overlays/human", None) in recording_visualizer.log
    assert scene.overlays == {"spot"}
    with pytest.raises(ValueError, match=r"points: shape \(1, 3\) is not \(T, 3\)"):
        scene.show_path("bad", points[:1], color=0)


def test_the_iframe_is_a_block_of_exactly_its_height(toy_model, recording_visualizer):
    from workbench.meshcat_scene import MeshcatScene

    markup = MeshcatScene(toy_model, visualizer=recording_visualizer).iframe_html(height=360)
    # an inline iframe overflows its box by a few px (an inner scrollbar); a block does not
    assert "display:block" in markup and "height:360px" in markup and "overflow:hidden" in markup


def test_the_camera_orbits_the_work_area_not_the_robot_base(toy_model, recording_visualizer):
    from workbench.meshcat_scene import DEFAULT_CAMERA, DEFAULT_TARGET

    scene = MeshcatScene(toy_model, visualizer=recording_visualizer, root="t")
    (group,) = [m for k, m in recording_visualizer.calls("set_transform") if k == "/Cameras/default"]
    np.testing.assert_allclose(group[:3, 3], DEFAULT_TARGET)
    props = dict(recording_visualizer.calls("set_property"))
    key, position = props["/Cameras/default/rotated/<object>"]
    offset = np.subtract(DEFAULT_CAMERA, DEFAULT_TARGET)
    assert key == "position"  # y-up: (x, z, -y) of the camera relative to its target
    np.testing.assert_allclose(position, [offset[0], offset[2], -offset[1]])
    assert scene.camera == DEFAULT_CAMERA  # labels face this world position
    assert np.linalg.norm(offset) < 1.2  # near enough for the objects' labels to be read
