"""Geometry of the spatial model (paper section 6): robots on the outer surface of a cylinder.

The cylinder's axis is the z axis; a robot at angle theta and height z has its sensor at
radius ``radius + sensor_height``. Two robots see each other when

- the straight segment between their sensors stays outside the cylinder (its projection on
  the xy plane never comes closer to the axis than ``radius``), so robots on opposite sides
  are hidden by the structure;
- the sensors are at most ``sensing_range`` apart;
- no third robot's body, a sphere of ``body_radius`` about its sensor, cuts the segment
  between the two: a robot standing between two others hides them from each other, while
  one behind a robot (its centre projecting outside the segment) hides nothing.

Lengths in metres. Every function works on a batch: positions are (..., N, 3).
"""

from __future__ import annotations

import math

import numpy as np
import torch

_EPS = 1e-12


def sensor_positions(theta: torch.Tensor, z: torch.Tensor, radius: float, sensor_height: float) -> torch.Tensor:
    """(..., N) angles (radians) and heights (m) -> (..., N, 3) sensor positions (m)."""
    r = radius + sensor_height
    return torch.stack([r * torch.cos(theta), r * torch.sin(theta), z], dim=-1)


def line_of_sight(
    pos: torch.Tensor, radius: float, sensing_range: float, body_radius: float
) -> torch.Tensor:
    """(B, N, 3) sensor positions -> (B, N, N) bool, True where robots i and j see each other
    (symmetric, False on the diagonal)."""
    N = pos.shape[-2]
    x, y, z = pos.unbind(-1)
    # coordinates one by one rather than as a size-3 last dimension: reductions over 3
    # elements cost more than the arithmetic at these sizes
    dx = x.unsqueeze(1) - x.unsqueeze(2)  # [b, i, j] = x_j - x_i
    dy = y.unsqueeze(1) - y.unsqueeze(2)
    dz = z.unsqueeze(1) - z.unsqueeze(2)
    dxy2 = dx * dx + dy * dy
    d2 = dxy2 + dz * dz  # squared distance between the sensors
    in_range = d2 <= sensing_range * sensing_range

    # closest approach of the segment's xy projection to the axis, at p_i + s d
    px, py = x.unsqueeze(2), y.unsqueeze(2)
    s = (-(px * dx + py * dy) / dxy2.clamp_min(_EPS)).clamp_(0.0, 1.0)
    cx, cy = px + s * dx, py + s * dy
    outside = cx * cx + cy * cy >= radius * radius

    eye = torch.eye(N, dtype=torch.bool, device=pos.device)
    visible = in_range & outside & ~eye
    if body_radius > 0 and N > 2:
        visible = _unoccluded(visible, d2, body_radius)
    return visible


def _unoccluded(visible: torch.Tensor, d2: torch.Tensor, body_radius: float) -> torch.Tensor:
    """``visible`` without the pairs whose segment some third robot k's body cuts.

    Only the pairs still visible are tested, each once (i < j). Everything follows from
    the squared distances: with w = c_k - p_i and d = p_j - p_i,
    w.d = (|w|^2 + |d|^2 - |c_k - p_j|^2) / 2 (law of cosines); k projects inside the
    segment iff 0 < w.d < |d|^2, and its squared distance to the line is
    |w|^2 - (w.d)^2 / |d|^2."""
    b, i, j = torch.triu(visible, diagonal=1).nonzero(as_tuple=True)
    ik = d2[b, i]  # (pairs, N): |c_k - p_i|^2 for every k
    jk = d2[b, j]
    ij = d2[b, i, j].unsqueeze(1)  # |d|^2
    dot = (ik + ij - jk) * 0.5
    near = ik * ij - dot * dot < body_radius * body_radius * ij
    cuts = (dot > 0) & (dot < ij) & near
    # the two ends of the segment are not in their own way
    k = torch.arange(d2.shape[-1], device=d2.device)
    cuts &= (k != i.unsqueeze(1)) & (k != j.unsqueeze(1))
    blocked = cuts.any(dim=1)
    out = visible.clone()
    out[b[blocked], i[blocked], j[blocked]] = False
    out[b[blocked], j[blocked], i[blocked]] = False
    return out


def arc_length(positions, radius: float):
    """(..., 3) positions (numpy or torch) -> (...) arc length along the circumference, in
    [0, 2 pi radius), metres: the horizontal axis of the unrolled cylinder map."""
    lib = torch if isinstance(positions, torch.Tensor) else np
    theta = lib.arctan2(positions[..., 1], positions[..., 0])
    return lib.remainder(theta, 2 * math.pi) * radius
