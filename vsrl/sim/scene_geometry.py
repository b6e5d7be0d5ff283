"""The simulated scene as triangle meshes, for a 3D viewer (the rerun recording).

Read off the compiled ``MjModel``, so it is exactly what MuJoCo simulates and the wrist camera
renders: every visible geom (geom groups 0-2, MuJoCo's default visibility, and alpha > 0) as a
triangle mesh in the frame of the body that carries it, with its colour, plus which bodies can
move. The arms' mesh geoms keep the vertices MuJoCo compiled (the example-robot-data collision
STLs the MJCF names); primitive geoms (plane, sphere, capsule, ellipsoid, cylinder, box) are
triangulated here. Poses per iteration are the bodies' ``xpos`` / ``xquat``.

Plain numpy arrays out (:meth:`SceneGeometry.as_arrays`): telemetry, which draws them, imports
nothing from vsrl.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

#: Geom groups MuJoCo renders by default (``mjvOption.geomgroup`` = 1 1 1 0 0 0): what the wrist
#: camera sees. Sites and helper geoms sit in groups 3-5.
VISIBLE_GROUPS = (0, 1, 2)
#: Half size [m] at most of a plane as drawn: the built-in floor is 20 m x 20 m, which would make
#: a viewer's auto-framed view a speck of arm; 1.5 m still holds the pedestal, table and arm.
PLANE_HALF_SIZE_MAX_M = 1.5
#: Facets around a round geom (cylinder, sphere, capsule, ellipsoid).
SEGMENTS = 32
#: MuJoCo's default geom rgba: a geom with a material and this rgba takes the material's colour.
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)


#: Geom types drawn here; a visible geom of another type (hfield, SDF) is left out and named
#: in :attr:`SceneGeometry.skipped`.
DRAWN_TYPES = ("plane", "sphere", "capsule", "ellipsoid", "cylinder", "box", "mesh")


@dataclass(frozen=True)
class GeomMesh:
    """One geom as a triangle mesh in the frame of its body.

    name: the geom's name (``geom_<id>`` when unnamed); geom_id: its index in the model;
    body: index into :attr:`SceneGeometry.body_names`; vertices (V, 3) float32 [m] and
    normals (V, 3) float32 (unit) in the body frame; faces (F, 3) uint32 vertex indices,
    counter-clockwise seen from outside; rgba (4,) float32 in [0, 1].
    """

    name: str
    geom_id: int
    geom_type: str
    body: int
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    rgba: np.ndarray


@dataclass(frozen=True)
class SceneGeometry:
    """The visible geometry of a model, grouped by body.

    body_names (B,): the bodies that carry at least one visible geom (MuJoCo's body 0,
    ``world``, included when it does); body_ids (B,) int their model indices; moving (B,) bool:
    whether the body can move (it is not welded to the world: a joint or a mocap body above it);
    meshes: one :class:`GeomMesh` per visible geom, in model order; skipped: names of the
    visible geoms of a type not in DRAWN_TYPES.
    """

    body_names: tuple[str, ...]
    body_ids: np.ndarray
    moving: np.ndarray
    meshes: tuple[GeomMesh, ...]
    skipped: tuple[str, ...] = ()

    def body_poses(self, data) -> tuple[np.ndarray, np.ndarray]:
        """The bodies' poses in the MuJoCo world now: positions (B, 3) [m] and unit quaternions
        (B, 4) (w, x, y, z), copies of ``data.xpos`` / ``data.xquat`` (``mujoco.MjData`` or
        dm_control's wrapper)."""
        return (np.array(data.xpos[self.body_ids], dtype=np.float64),
                np.array(data.xquat[self.body_ids], dtype=np.float64))

    def as_arrays(self, data) -> dict:
        """Plain data for a recorder's ``log_setup(scene=...)``: ``bodies`` (B,) names, ``moving``
        (B,) bool, ``positions`` (B, 3) [m] and ``quaternions_wxyz`` (B, 4) now, and ``meshes``,
        a list of dicts (``name``, ``body`` index, ``vertices``, ``faces``, ``normals``, ``rgba``)."""
        positions, quats = self.body_poses(data)
        return {"bodies": list(self.body_names), "moving": self.moving.copy(), "positions": positions,
                "quaternions_wxyz": quats,
                "meshes": [{"name": m.name, "body": m.body, "vertices": m.vertices, "faces": m.faces,
                            "normals": m.normals, "rgba": m.rgba} for m in self.meshes]}


def scene_geometry(model, *, groups=VISIBLE_GROUPS, segments: int = SEGMENTS) -> SceneGeometry:
    """The visible geoms of ``model`` (``mujoco.MjModel`` or dm_control's wrapper) as meshes
    in their bodies' frames; groups: the geom groups drawn; segments: facets around a round geom."""
    model = getattr(model, "ptr", model)
    visible = [g for g in range(model.ngeom)
               if int(model.geom_group[g]) in groups and _rgba(model, g)[3] > 0.0]
    keep = [g for g in visible if _type_name(model, g) in DRAWN_TYPES]
    skipped = tuple(model.geom(g).name or f"geom_{g}" for g in visible if g not in keep)
    body_of_geom = {g: int(model.geom_bodyid[g]) for g in keep}
    body_ids = sorted(set(body_of_geom.values()))
    index = {b: i for i, b in enumerate(body_ids)}
    meshes = []
    for g in keep:
        vertices, faces, normals = _geom_frame_mesh(model, g, segments)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        rot = rot.reshape(3, 3)
        meshes.append(GeomMesh(
            name=model.geom(g).name or f"geom_{g}", geom_id=g,
            geom_type=_type_name(model, g),
            body=index[body_of_geom[g]],
            vertices=(vertices @ rot.T + model.geom_pos[g]).astype(np.float32),
            faces=np.ascontiguousarray(faces, dtype=np.uint32),
            normals=(normals @ rot.T).astype(np.float32), rgba=_rgba(model, g)))
    ids = np.array(body_ids, dtype=np.int64)
    return SceneGeometry(body_names=tuple(model.body(b).name for b in body_ids), body_ids=ids,
                         moving=np.asarray(model.body_weldid[ids] != 0, dtype=bool) if len(ids)
                         else np.zeros(0, bool),
                         meshes=tuple(meshes), skipped=skipped)


def _type_name(model, g: int) -> str:
    return mujoco.mjtGeom(int(model.geom_type[g])).name.removeprefix("mjGEOM_").lower()


def _rgba(model, g: int) -> np.ndarray:
    """The colour MuJoCo draws geom g in: its material's, unless the geom sets its own rgba
    (a non-default one wins over the material, as in MuJoCo's renderer). Textures are not
    sampled: a textured material gives its flat rgba."""
    rgba = np.asarray(model.geom_rgba[g], dtype=np.float32)
    mat = int(model.geom_matid[g])
    if mat >= 0 and np.array_equal(rgba, _DEFAULT_RGBA):
        rgba = np.asarray(model.mat_rgba[mat], dtype=np.float32)
    return np.clip(rgba, 0.0, 1.0).copy()


def _geom_frame_mesh(model, g: int, n: int):
    """(vertices (V, 3), faces (F, 3), normals (V, 3)) of geom g in its own frame."""
    kind = int(model.geom_type[g])
    size = np.asarray(model.geom_size[g], dtype=np.float64)
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        return _mesh(model, int(model.geom_dataid[g]))
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return box(size)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return cylinder(size[0], size[1], n)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return ellipsoid((size[0],) * 3, n)
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return ellipsoid(size, n)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return capsule(size[0], size[1], n)
    if kind == mujoco.mjtGeom.mjGEOM_PLANE:
        half = [s if s > 0 else PLANE_HALF_SIZE_MAX_M for s in size[:2]]  # 0: infinite plane
        return plane(min(half[0], PLANE_HALF_SIZE_MAX_M), min(half[1], PLANE_HALF_SIZE_MAX_M))
    raise AssertionError(f"geom type {kind} is not in DRAWN_TYPES")  # filtered by the caller


def _mesh(model, m: int):
    """Mesh m as MuJoCo compiled it (in the geom's frame). MuJoCo indexes positions and normals
    separately per face corner; a vertex is made for each distinct (position, normal) pair, so
    creases keep their normals."""
    v0, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
    f0, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
    n0, nn = int(model.mesh_normaladr[m]), int(model.mesh_normalnum[m])
    positions = np.asarray(model.mesh_vert[v0:v0 + nv], dtype=np.float64)
    normals = np.asarray(model.mesh_normal[n0:n0 + nn], dtype=np.float64)
    face_vertex = np.asarray(model.mesh_face[f0:f0 + nf], dtype=np.int64)
    face_normal = np.asarray(model.mesh_facenormal[f0:f0 + nf], dtype=np.int64)
    pairs = np.stack([face_vertex.ravel(), face_normal.ravel()], axis=1)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    return positions[unique[:, 0]], inverse.reshape(-1, 3), _unit(normals[unique[:, 1]])


# ----- primitives, in the geom frame (MuJoCo's sizes: half extents, radius, half height) ------


def box(half):
    """Box of half sizes (hx, hy, hz) [m]: 24 vertices (flat normals per side), 12 triangles."""
    hx, hy, hz = (float(h) for h in half[:3])
    vertices, normals, faces = [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            normal = np.zeros(3)
            normal[axis] = sign
            u, v = np.roll(np.eye(3), -axis, axis=0)[1:]  # the side's in-plane axes, u x v = axis
            if sign < 0:
                u, v = v, u
            base = len(vertices)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                vertices.append((normal + a * u + b * v) * (hx, hy, hz))
                normals.append(normal)
            faces += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return np.array(vertices), np.array(faces), np.array(normals)


def cylinder(radius: float, half_height: float, n: int = SEGMENTS):
    """Cylinder along z: n side facets (radial normals) and two capping fans (normals +-z)."""
    angle = 2 * math.pi * np.arange(n) / n
    ring = np.stack([np.cos(angle), np.sin(angle), np.zeros(n)], axis=1)
    top = ring * (radius, radius, 0) + (0, 0, half_height)
    bottom = ring * (radius, radius, 0) - (0, 0, half_height)
    k = np.arange(n)
    k1 = (k + 1) % n
    side_v = np.concatenate([bottom, top])
    side_f = np.concatenate([np.stack([k, k1, n + k1], 1), np.stack([k, n + k1, n + k], 1)])
    side_n = np.concatenate([ring, ring])
    vertices, faces, normals = [side_v], [side_f], [side_n]
    for z, ring_v, up in ((half_height, top, 1.0), (-half_height, bottom, -1.0)):
        base = sum(len(v) for v in vertices)
        vertices.append(np.concatenate([[[0.0, 0.0, z]], ring_v]))
        normals.append(np.tile([0.0, 0.0, up], (n + 1, 1)))
        fan = np.stack([np.zeros(n, int), 1 + k, 1 + k1], 1) if up > 0 else \
            np.stack([np.zeros(n, int), 1 + k1, 1 + k], 1)
        faces.append(base + fan)
    return np.concatenate(vertices), np.concatenate(faces), np.concatenate(normals)


def _latitude_grid(latitudes, offsets_z, n: int):
    """A surface of revolution about z from rings at `latitudes` [rad] (ascending, -pi/2..pi/2),
    ring i shifted by offsets_z[i]: unit-sphere normals, (vertices, faces, normals)."""
    angle = 2 * math.pi * np.arange(n + 1) / n  # seam column repeated: no wrap-around indices
    lat = np.asarray(latitudes)[:, None]
    normals = np.stack([np.cos(lat) * np.cos(angle), np.cos(lat) * np.sin(angle),
                        np.sin(lat) * np.ones_like(angle)], axis=-1)
    vertices = normals + np.stack([np.zeros_like(normals[..., 0])] * 2
                                  + [np.asarray(offsets_z, float)[:, None] * np.ones(n + 1)], axis=-1)
    rows, cols = len(latitudes), n + 1
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(n), indexing="ij")
    a, b = i * cols + j, i * cols + j + 1
    c, d = (i + 1) * cols + j + 1, (i + 1) * cols + j
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return vertices.reshape(-1, 3), faces, normals.reshape(-1, 3)


def ellipsoid(radii, n: int = SEGMENTS):
    """Ellipsoid of semi-axes (a, b, c) [m] (a sphere when equal), as a latitude-longitude grid."""
    rings = max(n // 2, 2) + 1
    lat = np.linspace(-math.pi / 2, math.pi / 2, rings)
    unit, faces, _ = _latitude_grid(lat, np.zeros(rings), n)
    r = np.asarray(radii, dtype=np.float64)[:3]
    return unit * r, faces, _unit(unit / r)  # an ellipsoid's normal is p / r^2 = unit / r


def capsule(radius: float, half_height: float, n: int = SEGMENTS):
    """Capsule along z: two hemispheres of `radius` at z = +-half_height joined by a cylinder
    (the equator ring twice, once per hemisphere)."""
    half_rings = max(n // 4, 2) + 1
    south = np.linspace(-math.pi / 2, 0.0, half_rings)
    north = np.linspace(0.0, math.pi / 2, half_rings)
    lat = np.concatenate([south, north])
    offsets = np.concatenate([np.full(half_rings, -half_height / radius), np.full(half_rings, half_height / radius)])
    unit, faces, normals = _latitude_grid(lat, offsets, n)
    return unit * radius, faces, normals


def plane(half_x: float, half_y: float):
    """Rectangle in z = 0 of half sizes (half_x, half_y) [m], normal +z: 4 vertices, 2 triangles."""
    vertices = np.array([[-half_x, -half_y, 0.0], [half_x, -half_y, 0.0], [half_x, half_y, 0.0],
                         [-half_x, half_y, 0.0]])
    return vertices, np.array([[0, 1, 2], [0, 2, 3]]), np.tile([0.0, 0.0, 1.0], (4, 1))


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(norm > 0, norm, 1.0)
