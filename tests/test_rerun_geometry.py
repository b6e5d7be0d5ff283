"""The simulated scene in the rerun recording: geometry read off the compiled MJCF
(vsrl.sim.scene_geometry), logged once as static meshes, with a transform per moving body per
iteration that is MuJoCo's own body pose."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest
from rrd_reader import count_rows, count_static_rows, entity_components, read_transforms

from vsrl.sim import assets
from vsrl.sim.scene_geometry import (DRAWN_TYPES, VISIBLE_GROUPS, box, capsule, cylinder, ellipsoid,
                                     scene_geometry)
from vsrl.telemetry import RerunRecorder, blueprint

SCENES = [("arm", target, robot) for target, robot in itertools.product(("points", "blobs"), ("ur5", "panda"))] + [
    ("free", "points", "ur5"), ("free", "blobs", "ur5")]


@pytest.fixture(scope="module", params=SCENES, ids=lambda s: "-".join(s))
def compiled(request):
    plant, target, robot = request.param
    model = assets.compile_scene(plant, target, robot=robot)
    return model, scene_geometry(model)


def _quat_matrix(q):
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return m.reshape(3, 3)


def test_one_finite_mesh_per_visible_geom(compiled):
    model, geo = compiled
    visible = [g for g in range(model.ngeom) if model.geom_group[g] in VISIBLE_GROUPS]
    assert [m.geom_id for m in geo.meshes] == visible and geo.skipped == ()
    assert {"box", "cylinder", "plane"} <= {m.geom_type for m in geo.meshes} <= set(DRAWN_TYPES)
    for m in geo.meshes:
        assert m.vertices.ndim == 2 and m.vertices.shape[1] == 3 and len(m.vertices) >= 3, m.name
        assert np.isfinite(m.vertices).all() and np.isfinite(m.normals).all(), m.name
        assert m.normals.shape == m.vertices.shape
        np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-5, err_msg=m.name)
        assert m.faces.dtype == np.uint32 and m.faces.shape[1] == 3 and len(m.faces) >= 1
        assert m.faces.max() < len(m.vertices), m.name
        assert m.rgba.shape == (4,) and ((0 <= m.rgba) & (m.rgba <= 1)).all() and m.rgba[3] > 0
        assert geo.body_names[m.body] == model.body(int(model.geom_bodyid[m.geom_id])).name
    names = {m.name for m in geo.meshes}
    assert {"floor", "pedestal", "table", "target_plate"} <= names
    # Colours are the MJCF materials' (the table's wood, the white plate).
    rgba = {m.name: m.rgba for m in geo.meshes}
    np.testing.assert_allclose(rgba["table"], [0.55, 0.45, 0.35, 1.0], atol=1e-6)
    np.testing.assert_allclose(rgba["target_plate"], [0.96, 0.96, 0.96, 1.0], atol=1e-6)


def test_bodies_move_as_mujoco_moves_them_and_meshes_sit_on_their_geoms(compiled):
    """Random joint angles (or mocap pose): the poses handed to the recorder are xpos/xquat,
    and every mesh, placed by its body's pose, lies inside MuJoCo's own bounding box of its geom
    (geom_aabb, in the geom frame at geom_xpos/geom_xmat) and fills most of it."""
    model, geo = compiled
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    data.qpos[:] = model.key_qpos[0] + rng.uniform(-0.5, 0.5, model.nq) if model.nkey else data.qpos
    if model.nmocap:
        data.mocap_pos[0] += rng.uniform(-0.2, 0.2, 3)
        q = rng.normal(size=4)
        data.mocap_quat[0] = q / np.linalg.norm(q)
    mujoco.mj_forward(model, data)
    positions, quats = geo.body_poses(data)
    np.testing.assert_array_equal(positions, data.xpos[geo.body_ids])
    np.testing.assert_array_equal(quats, data.xquat[geo.body_ids])
    assert geo.moving.tolist() == [bool(model.body_weldid[b]) for b in geo.body_ids]
    assert geo.moving.any() and not geo.moving.all()
    for m in geo.meshes:
        if m.geom_type == "plane":
            continue
        world = m.vertices @ _quat_matrix(quats[m.body]).T + positions[m.body]
        in_geom = (world - data.geom_xpos[m.geom_id]) @ data.geom_xmat[m.geom_id].reshape(3, 3)
        centre, half = model.geom_aabb[m.geom_id, :3], model.geom_aabb[m.geom_id, 3:]
        assert (np.abs(in_geom - centre) <= half + 1e-5).all(), m.name
        extent = 0.5 * (in_geom.max(axis=0) - in_geom.min(axis=0))
        assert (extent >= 0.95 * half).all(), (m.name, extent, half)


@pytest.mark.parametrize("make, volume", [
    (lambda: box((0.1, 0.2, 0.3)), 8 * 0.1 * 0.2 * 0.3),
    (lambda: cylinder(0.1, 0.2, 64), np.pi * 0.1 ** 2 * 0.4),
    (lambda: ellipsoid((0.1, 0.2, 0.3), 64), 4 / 3 * np.pi * 0.1 * 0.2 * 0.3),
    (lambda: capsule(0.1, 0.2, 64), np.pi * 0.1 ** 2 * 0.4 + 4 / 3 * np.pi * 0.1 ** 3),
])
def test_primitives_are_closed_and_face_outward(make, volume):
    """Divergence theorem: the signed volume of a closed mesh with outward (counter-clockwise)
    faces is its volume, positive; normals point away from the centre."""
    v, f, n = make()
    signed = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6
    assert signed == pytest.approx(volume, rel=0.02)
    assert (np.einsum("ij,ij->i", n, v) > -1e-12).all()


def test_a_short_run_records_the_meshes_once_and_a_pose_per_moving_body_per_iteration(make_episode, tmp_path):
    from vsrl.servo import task_run

    ep = make_episode('features.source="exact"', "controller.max_iterations=4", "run.figures=false",
                      'run.rerun="save"', task="6_3_ibvs")
    env = ep.env
    seen = []
    real = env.body_poses
    env.body_poses = lambda: seen.append(real()) or seen[-1]
    outcome = task_run.servo(ep, out=tmp_path, recording="save")
    assert outcome.summary["recording_complete"] is True
    path = tmp_path / "recording.rrd"
    geo = env.scene_geometry
    n = outcome.result.iterations
    assert n == 4 and len(seen) == n
    found = entity_components(path)
    for m in geo.meshes:
        entity = blueprint.scene_mesh_path(geo.body_names[m.body], m.name)
        assert count_static_rows(path, entity, "Mesh3D:vertex_positions") == 1, entity
        assert count_rows(path, entity, "Mesh3D:vertex_positions") == 0, entity
    for b, name in enumerate(geo.body_names):
        entity = blueprint.scene_body_path(name)
        if geo.moving[b]:
            its, trans, quat_xyzw = read_transforms(path, entity)
            np.testing.assert_array_equal(its, np.arange(1, n + 1))
            np.testing.assert_allclose(trans, [p[b] for p, _ in seen], atol=1e-12)
            np.testing.assert_allclose(quat_xyzw, [q[b][[1, 2, 3, 0]] for _, q in seen], atol=1e-7)
            assert count_static_rows(path, entity, "Transform3D:translation") == 0
        else:
            assert count_static_rows(path, entity, "Transform3D:translation") == 1, entity
            assert count_rows(path, entity, "Transform3D:translation") == 0, entity
    # The poses are the ones of the camera the run logged: the wrist link carries the optical frame.
    assert "Transform3D:translation" in found["world/camera"]
    assert "world/arm" not in found  # the skeleton polyline gave way to the meshes


def test_bad_body_poses_are_counted_not_raised(tmp_path):
    path = tmp_path / "bad.rrd"
    rec = RerunRecorder("save", path)
    tri = {"name": "tri", "body": 1, "vertices": np.eye(3), "faces": [[0, 1, 2]], "normals": None,
           "rgba": [1.0, 0.0, 0.0, 1.0]}
    rec.log_setup(image_size=(64, 48), fu=50.0, fv=50.0, u0=32.0, v0=24.0,
                  scene={"bodies": ["world", "link"], "moving": [False, True], "positions": np.zeros((2, 3)),
                         "quaternions_wxyz": np.tile([1.0, 0, 0, 0], (2, 1)), "meshes": [tri]})
    pose = (np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))
    rec.log_iteration(iteration=1, t=0.0, body_poses_w=pose, error_norm=1.0)
    rec.log_iteration(iteration=2, t=1.0, body_poses_w=(np.zeros((3, 3)), pose[1]), error_norm=1.0)  # 3 bodies
    rec.log_iteration(iteration=3, t=2.0, body_poses_w=42, error_norm=1.0)  # not a pair
    rec.log_iteration(iteration=4, t=3.0, body_poses_w=pose, error_norm=1.0)
    rec.close()
    assert rec.failures == 2 and not rec.complete
    its, _, _ = read_transforms(path, "world/scene/link")
    assert its.tolist() == [1, 4]
    assert count_static_rows(path, "world/scene/link/tri", "Mesh3D:vertex_positions") == 1
