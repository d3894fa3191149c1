"""A synthetic biopsy pose cloud: the stand-in for the thesis's tracked data, which is not public.

SYNTHETIC DATA. The thesis optimised the robot on 10,954 probe poses tracked (NDI Polaris
Spectra) during the TRUS-guided biopsies of 22 patients (section 2); that data set has not been
published. This module generates a cloud of the same size and structure from a simple,
documented model, so the pipeline (loading, eq 4, base frame, Algorithm 1) can run end to end.
Results on it are results on this model, not on patients.

The model (every number is a field of :class:`SyntheticSpec`):

* Each patient lies with the anal verge, the probe's pivot, at a point of the room that varies
  between patients (``pivot_std``), and with the rectal axis tilted a little (``tilt_std``).
* The probe's frame: ``z`` its longitudinal axis towards the tip (the blue vectors of Fig 3),
  ``y`` normal to its front face (green), ``x = y x z``. The marker sits on the handle, on the
  axis ``pivot_distance`` behind the pivot and ``marker_offset`` towards the front face.
* A 12-core sextant protocol: from the centre the urologist visits the six cores of the left
  lobe (lateral base, mid, apex, then medial apex, mid, base) and the six of the right, and
  returns. A core is a direction of the probe about the pivot: lateral yaw
  (``+-yaw_amplitude`` for lateral cores, ``medial_fraction`` of it for medial ones), pitch
  (base ``+pitch_amplitude``, mid 0, apex ``-pitch_amplitude``), a roll about the probe axis
  towards the lobe (``roll_amplitude``) and an insertion depth (``depth_amplitude``, deeper for
  the base). Every core gets its own jitter (``core_jitter``, a fraction of each amplitude).
  Moves between cores follow minimum-jerk profiles over ``move_fraction`` of each segment, the
  rest is a dwell. Rotation about the pivot makes the marker travel on arches (Fig 3).
* Hand tremor: three sinusoids per angle, 1-4 Hz, ``tremor`` amplitude; tracker noise
  ``position_noise`` (RMS per axis) and ``angle_noise``.
* Frames are sampled at ``rate`` Hz; the 10,954 poses are split between the 22 patients by a
  Dirichlet draw, so patients have different exam lengths.
* Everything is expressed in a tracker frame placed at ``tracker_pose`` (a rotation vector and a
  translation), so the base-frame transform of section 4.2 has real work to do.

The same ``seed`` gives the same cloud, bit for bit, on any machine with the same numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from falcon_twin.data.cloud import PoseCloud

__all__ = ["SyntheticSpec", "synthetic_cloud"]

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class SyntheticSpec:
    """Parameters of the synthetic cloud (SI: metres, radians, seconds)."""

    n_patients: int = 22
    n_poses: int = 10954
    seed: int = 2017
    rate: float = 10.0  # Hz, tracker frames kept
    pivot_distance: tuple[float, float] = (0.140, 0.190)  # m, uniform per patient
    marker_offset: float = 0.030  # m, marker off the probe axis towards the front face
    pivot_std: float = 0.008  # m per axis, patient placement
    tilt_std: float = 5.0 * _DEG  # rectal axis tilt between patients
    # lateral cores, per patient: a lateral core ~20 mm off the axis at ~50 mm past the pivot
    # needs atan(20 / 50) = 22 deg; the range allows for gland size and operator habit.
    yaw_amplitude: tuple[float, float] = (15 * _DEG, 30 * _DEG)
    medial_fraction: float = 0.45
    pitch_amplitude: tuple[float, float] = (8 * _DEG, 15 * _DEG)
    roll_amplitude: tuple[float, float] = (20 * _DEG, 45 * _DEG)
    depth_amplitude: float = 0.008  # m, base cores deeper, apex cores shallower
    core_jitter: float = 0.15  # fraction of each amplitude, per core
    move_fraction: float = 0.6
    tremor: float = 0.5 * _DEG
    position_noise: float = 0.25e-3 / math.sqrt(3)  # m RMS per axis (Polaris: 0.25 mm RMS)
    angle_noise: float = 0.1 * _DEG
    tracker_pose: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.35, -1.10, 0.40),  # rotation vector, rad: room -> tracker
        (-0.120, 0.080, -1.450),  # m: room origin in the tracker frame
    )

    def __post_init__(self) -> None:
        if self.n_patients < 1:
            raise ValueError(f"n_patients must be >= 1, got {self.n_patients!r}")
        if self.n_poses < 14 * self.n_patients:
            raise ValueError(
                f"n_poses must be at least 14 per patient ({14 * self.n_patients}), "
                f"got {self.n_poses!r}"
            )
        if not self.rate > 0:
            raise ValueError(f"rate must be positive, got {self.rate!r}")


# Sextant waypoints: (side, lateral?, level) with level +1 base, 0 mid, -1 apex.
_CORES = [(-1, True, 1), (-1, True, 0), (-1, True, -1), (-1, False, -1), (-1, False, 0),
          (-1, False, 1), (1, False, 1), (1, False, 0), (1, False, -1), (1, True, -1),
          (1, True, 0), (1, True, 1)]


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def _patient(rng: np.random.Generator, spec: SyntheticSpec, n: int):
    L = rng.uniform(*spec.pivot_distance)
    A_yaw = rng.uniform(*spec.yaw_amplitude)
    A_pitch = rng.uniform(*spec.pitch_amplitude)
    A_roll = rng.uniform(*spec.roll_amplitude)
    j = spec.core_jitter
    way = [(0.0, 0.0, 0.0, 0.0)]
    for side, lateral, level in _CORES:
        f = 1.0 if lateral else spec.medial_fraction
        way.append((
            side * f * A_yaw * (1 + j * rng.standard_normal()),
            level * A_pitch + j * A_pitch * rng.standard_normal(),
            side * A_roll * (1 + j * rng.standard_normal()),
            level * spec.depth_amplitude + j * spec.depth_amplitude * rng.standard_normal(),
        ))
    way.append((0.0, 0.0, 0.0, 0.0))
    way = np.array(way)  # (14, 4): yaw, pitch, roll, depth
    t = np.arange(n) / spec.rate
    seg = len(way) - 1
    u = np.linspace(0.0, seg, n, endpoint=False) if n > 1 else np.zeros(1)
    k = np.minimum(u.astype(int), seg - 1)
    tau = np.clip((u - k) / spec.move_fraction, 0.0, 1.0)
    s = _min_jerk(tau)[:, None]
    traj = way[k] + s * (way[k + 1] - way[k])
    for col in range(3):
        freq = rng.uniform(1.0, 4.0, 3)
        phase = rng.uniform(0.0, 2 * math.pi, 3)
        traj[:, col] += spec.tremor / 3 * np.sin(2 * math.pi * freq * t[:, None] + phase).sum(1)
    yaw, pitch, roll, depth = traj.T
    R_probe = (Rotation.from_euler("y", yaw[:, None]) * Rotation.from_euler("x", -pitch[:, None])
               * Rotation.from_euler("z", roll[:, None]))
    # Marker on the handle: behind the pivot along the probe axis, offset towards the front face.
    marker_local = np.stack([np.zeros(n), np.full(n, spec.marker_offset), -(L + depth)], axis=1)
    pivot = spec.pivot_std * rng.standard_normal(3)
    tilt = Rotation.from_rotvec(spec.tilt_std * rng.standard_normal(3))
    R_room = tilt * R_probe
    p_room = pivot + tilt.apply(R_probe.apply(marker_local))
    return t, p_room, R_room


def synthetic_cloud(spec: SyntheticSpec | None = None, **changes) -> PoseCloud:
    """Generate the synthetic cloud (see the module docstring); keywords override
    :class:`SyntheticSpec` fields, e.g. ``synthetic_cloud(seed=3, n_poses=2000)``."""
    if spec is None:
        spec = SyntheticSpec(**changes)
    elif changes:
        spec = SyntheticSpec(**{**spec.__dict__, **changes})
    rng = np.random.default_rng(spec.seed)
    share = rng.dirichlet(np.full(spec.n_patients, 20.0))
    extra = spec.n_poses - 14 * spec.n_patients
    counts = 14 + np.floor(share * extra).astype(int)
    counts[: spec.n_poses - counts.sum()] += 1
    rot_tracker = Rotation.from_rotvec(spec.tracker_pose[0])
    origin = np.asarray(spec.tracker_pose[1])
    times, pos, quat, pat = [], [], [], []
    for i, n in enumerate(counts):
        t, p_room, R_room = _patient(rng, spec, int(n))
        noise_R = Rotation.from_rotvec(spec.angle_noise * rng.standard_normal((n, 3)))
        R = rot_tracker * R_room * noise_R
        # Noise is drawn in the room frame (same statistics), so the cloud seen from another
        # tracker placement is the same cloud, rigidly moved.
        p_room = p_room + spec.position_noise * rng.standard_normal((n, 3))
        p = origin + rot_tracker.apply(p_room)
        q = R.as_quat(scalar_first=True)
        q = np.where(q[:, :1] < 0, -q, q)
        times.append(t)
        pos.append(p)
        quat.append(q)
        pat.append(np.full(n, i + 1))
    desc = (f"synthetic, falcon_twin.data.synthetic seed {spec.seed}: sextant-protocol model, "
            "not patient data")
    return PoseCloud(np.concatenate(times), np.concatenate(pos), np.concatenate(quat),
                     np.concatenate(pat), synthetic=True, description=desc)
