"""Read back what a `RerunRecorder` saved, with rerun 0.41's chunk API (`rerun.chunk.RrdReader`).

rerun 0.41 dropped `rerun.dataframe`; its DataFusion query path needs the optional `datafusion`
package, so this reads raw chunks (Arrow record batches) instead, which needs only pyarrow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _chunks(path: str | Path):
    from rerun.chunk import RrdReader

    return RrdReader(str(path)).stream()


def entity_components(path: str | Path) -> dict[str, set[str]]:
    """Entity path (without the leading "/") -> set of "Archetype:component" columns logged on it."""
    out: dict[str, set[str]] = {}
    for chunk in _chunks(path):
        names = set(chunk.to_record_batch().schema.names) - set(chunk.timeline_names)
        names.discard("rerun.controls.RowId")
        out.setdefault(chunk.entity_path.lstrip("/"), set()).update(names)
    return out


def read_scalars(path: str | Path, entity: str, timeline: str = "iteration") -> tuple[np.ndarray, np.ndarray]:
    """Time series logged as `rr.Scalars` on `entity`: (index (T,), values (T, k)), sorted by index.

    index is the `timeline` value (iteration number, or sim_time in ns for "sim_time").
    """
    index, values = [], []
    for chunk in _chunks(path):
        if chunk.entity_path.lstrip("/") != entity.lstrip("/") or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        index.extend(batch.column(timeline).cast("int64").to_pylist())
        values.extend(batch.column("Scalars:scalars").to_pylist())
    order = np.argsort(index, kind="stable")
    return np.asarray(index, dtype=np.int64)[order], np.asarray(values, dtype=np.float64)[order]


def count_rows(path: str | Path, entity: str, component: str) -> int:
    """Number of temporal rows on `entity` that carry `component` (e.g. "EncodedImage:blob")."""
    n = 0
    for chunk in _chunks(path):
        if chunk.entity_path.lstrip("/") == entity.lstrip("/") and not chunk.is_static:
            batch = chunk.to_record_batch()
            if component in batch.schema.names:
                n += batch.num_rows - batch.column(component).null_count
    return n


def count_static_rows(path: str | Path, entity: str, component: str) -> int:
    """Number of static rows on `entity` that carry `component` (e.g. "Mesh3D:vertex_positions")."""
    n = 0
    for chunk in _chunks(path):
        if chunk.entity_path.lstrip("/") == entity.lstrip("/") and chunk.is_static:
            batch = chunk.to_record_batch()
            if component in batch.schema.names:
                n += batch.num_rows - batch.column(component).null_count
    return n


def read_transforms(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Temporal `rr.Transform3D` rows of `entity` with translation and quaternion: iteration (T,),
    translations (T, 3) and quaternions (T, 4) (x, y, z, w), sorted by iteration."""
    its, trans, quats = [], [], []
    for chunk in _chunks(path):
        if chunk.entity_path.lstrip("/") != entity.lstrip("/") or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "Transform3D:translation" not in batch.schema.names:
            continue
        its.extend(batch.column("iteration").cast("int64").to_pylist())
        trans.extend(row[0] for row in batch.column("Transform3D:translation").to_pylist())
        quats.extend(row[0] for row in batch.column("Transform3D:quaternion").to_pylist())
    order = np.argsort(its, kind="stable")
    return (np.asarray(its, dtype=np.int64)[order], np.asarray(trans, dtype=np.float64)[order],
            np.asarray(quats, dtype=np.float64)[order])
