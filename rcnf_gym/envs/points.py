"""Object point sets: a fixed number of 2-D image points per object of interest.

Two sources give the same shape ``(N, 2)`` and convention (see :mod:`rcnf_gym.envs.camera`):

* :class:`GeometryPointSource` samples a 5x5x5 grid inside every collision geom of an object at its
  live pose and projects it through the camera (the paper's supplementary recipe; no rendering).
* :class:`SegmentationPointSource` renders MuJoCo's per-geom segmentation, grid-samples each
  object's mask and resamples it to the same count (the mask pipeline, without SAM2 weights).

``N`` is split over the task's objects by :func:`split_points`; point ``i`` belongs to object
``object_index[i]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rcnf_gym.envs.camera import (
    camera_transform,
    depth_in_front,
    pixels_to_normalised,
    project_to_pixels,
    raw_model_data,
)
from rcnf_gym.envs.libero_scene import render_offscreen

GRID = np.linspace(-0.8, 0.8, 5)  # 5 samples per axis, kept inside the geom's bounding box
MJOBJ_GEOM = 5  # mujoco.mjtObj.mjOBJ_GEOM


def split_points(num_points: int, num_objects: int) -> list[int]:
    """Split ``num_points`` as evenly as possible over ``num_objects`` (the first get the remainder).

    >>> split_points(64, 3)
    [22, 21, 21]
    """
    if num_objects < 1 or num_points < num_objects:
        raise ValueError(f"num_points={num_points} must be at least the number of objects ({num_objects})")
    base, extra = divmod(num_points, num_objects)
    return [base + (1 if i < extra else 0) for i in range(num_objects)]


def evenly_spaced(count: int, total: int) -> np.ndarray:
    """``count`` deterministic indices spread over ``range(total)`` (with repeats if total < count)."""
    return np.floor(np.arange(count) * total / count).astype(np.int64)


def subtree_geoms(model, body_id: int, collision_only: bool) -> np.ndarray:
    """Geom ids of a body and all its descendants; collision geoms only if asked."""
    bodies = {body_id}
    for b in range(body_id + 1, model.nbody):
        if int(model.body_parentid[b]) in bodies:
            bodies.add(b)
    geoms = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in bodies]
    if collision_only:
        geoms = [g for g in geoms if model.geom_contype[g] != 0 or model.geom_conaffinity[g] != 0]
    return np.asarray(geoms, dtype=np.int64)


@dataclass
class PointLayout:
    """Which MuJoCo bodies make up each object of interest, and how many points each gets."""

    names: tuple[str, ...]
    body_ids: tuple[int, ...]
    counts: tuple[int, ...]
    object_index: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.object_index = np.repeat(np.arange(len(self.counts)), self.counts)

    @property
    def num_points(self) -> int:
        return int(sum(self.counts))


class GeometryPointSource:
    """Project a 5x5x5 grid inside each collision geom of each object through the camera."""

    def __init__(self, sim, layout: PointLayout, camera_name: str, height: int, width: int) -> None:
        self.layout, self.camera_name, self.height, self.width = layout, camera_name, height, width
        model, _ = raw_model_data(sim)
        grid = np.stack(np.meshgrid(GRID, GRID, GRID, indexing="ij"), axis=-1).reshape(-1, 3)
        geom_of_point, local = [], []
        for body_id, count in zip(layout.body_ids, layout.counts, strict=True):
            geoms = subtree_geoms(model, body_id, collision_only=True)
            if geoms.size == 0:
                geoms = subtree_geoms(model, body_id, collision_only=False)
            if geoms.size == 0:
                raise ValueError(f"body id {body_id} has no geoms to sample points from")
            # model.geom_aabb: (centre xyz, half-size xyz) in the geom frame, valid for every geom type
            aabb = model.geom_aabb[geoms]
            offsets = aabb[:, None, :3] + grid[None] * aabb[:, None, 3:]
            all_geoms = np.repeat(geoms, len(grid))
            pick = evenly_spaced(count, len(all_geoms))
            geom_of_point.append(all_geoms[pick])
            local.append(offsets.reshape(-1, 3)[pick])
        self.geom_of_point = np.concatenate(geom_of_point)
        self.local = np.concatenate(local)
        self.transform = camera_transform(sim, camera_name, height, width)

    def world_points(self, sim) -> np.ndarray:
        """The sampled points in world coordinates at the current state, ``(N, 3)``."""
        _, data = raw_model_data(sim)
        pos = data.geom_xpos[self.geom_of_point]
        rot = data.geom_xmat[self.geom_of_point].reshape(-1, 3, 3)
        return pos + np.einsum("nij,nj->ni", rot, self.local)

    def __call__(self, sim) -> tuple[np.ndarray, dict]:
        points, clipped = project_to_image(self.world_points(sim), self.transform, self.height, self.width)
        return points, {"points_clipped": clipped}


def project_to_image(
    world: np.ndarray, transform: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, int]:
    """World points ``(N, 3)`` as float32 image points in [-1, 1] (clipped), and how many were clipped
    (outside the image or behind the camera)."""
    pixels = project_to_pixels(world, transform)
    inside = (
        depth_in_front(world, transform)
        & (pixels[:, 0] >= 0)
        & (pixels[:, 0] <= width)
        & (pixels[:, 1] >= 0)
        & (pixels[:, 1] <= height)
    )
    points = np.clip(pixels_to_normalised(pixels, height, width), -1.0, 1.0)
    return points.astype(np.float32), int((~inside).sum())


class SegmentationPointSource:
    """Grid-sample each object's mask in MuJoCo's per-geom segmentation render."""

    def __init__(self, sim, layout: PointLayout, camera_name: str, height: int, width: int) -> None:
        self.layout, self.camera_name, self.height, self.width = layout, camera_name, height, width
        model = sim.model._model
        self.geom_to_object = np.full(model.ngeom + 1, -1, dtype=np.int64)
        for k, body_id in enumerate(layout.body_ids):
            self.geom_to_object[subtree_geoms(model, body_id, collision_only=False)] = k
        self.fallback = GeometryPointSource(sim, layout, camera_name, height, width)
        self.last: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the last points (a new episode)."""
        self.last = None

    def render_segmentation(self, sim) -> np.ndarray:
        """Upright ``(H, W)`` map of object index per pixel (-1: none of the objects of interest)."""
        seg = render_offscreen(
            sim, camera_name=self.camera_name, height=self.height, width=self.width, segmentation=True
        )
        seg = seg[::-1]
        ids = np.where(seg[..., 0] == MJOBJ_GEOM, seg[..., 1], -1)
        ids = np.where((ids >= 0) & (ids < len(self.geom_to_object) - 1), ids, len(self.geom_to_object) - 1)
        return self.geom_to_object[ids]

    def points_from_mask(self, mask: np.ndarray, count: int) -> np.ndarray | None:
        """``count`` normalised points on a regular grid over the mask; None if it is empty."""
        rows, cols = np.nonzero(mask)
        if rows.size == 0:
            return None
        stride = max(1, int(np.sqrt(rows.size / count)))
        on_grid = (rows % stride == 0) & (cols % stride == 0)
        if on_grid.sum() >= min(count, rows.size):
            rows, cols = rows[on_grid], cols[on_grid]
        pick = evenly_spaced(count, rows.size)
        pixels = np.stack([cols[pick] + 0.5, rows[pick] + 0.5], axis=-1).astype(np.float64)
        return pixels_to_normalised(pixels, self.height, self.width)

    def __call__(self, sim) -> tuple[np.ndarray, dict]:
        labels = self.render_segmentation(sim)
        previous = self.last if self.last is not None else self.fallback(sim)[0]
        out = previous.astype(np.float64).copy()
        visible = np.ones(len(self.layout.counts), dtype=bool)
        start = 0
        for k, count in enumerate(self.layout.counts):
            pts = self.points_from_mask(labels == k, count)
            if pts is None:
                visible[k] = False
            else:
                out[start : start + count] = pts
            start += count
        self.last = out.astype(np.float32)
        return self.last.copy(), {"points_visible": visible}
