"""Rad-R-like scenes: a parking-lot aisle seen from a slowly moving vehicle.

World frame: x along the aisle (the vehicle's driving direction), y to the left, z up, metres.
The vehicle drives along y = 0; the radar sits at the front at ``MountState.height_m``.
Vehicle frame: the world frame translated to the radar. Radar frame: the vehicle frame rotated
by the mounting yaw/pitch (the boresight), so a point at vehicle-frame azimuth ``theta`` is
measured at about ``theta - yaw``; its radial speed, however, follows the *vehicle-frame* geometry
(``-v cos(theta)`` for a static point at ego speed ``v``).

Rad-R scenes are mostly static private lots at low speed (cascade-format "Observed fault
signatures"): rows of parked cars (clusters of scatterers), poles, walls (lines of scatterers),
ground clutter (many weak scatterers) and an occasional pedestrian or slow car. Each recording
draws its own scene, ego-speed profile, speed-stream availability, mounting micro-offsets and
calibration drift from its own generator.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..radar import CascadeGeometry, ChirpProfile
from .fmcw import LinkBudget, Scatterers

KIND_NAMES: tuple[str, ...] = ("ground", "car", "pole", "wall", "pedestrian", "moving_car")   # 0-3 static
KIND = {name: i for i, name in enumerate(KIND_NAMES)}


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SceneConfig:
    """Physical layout of a parking-lot aisle scene (lengths m, speeds m/s, RCS dBsm)."""

    aisle_half_width_m: tuple[float, float] = (2.5, 4.0)   # half of a 5-8 m lot aisle (EU lots: 6 m)
    parking_slot_m: float = 2.5                              # perpendicular bay width (EU standard 2.5 m)
    car_length_m: float = 4.5                                # compact-car length
    occupancy: tuple[float, float] = (0.4, 0.9)              # fraction of bays occupied, drawn per recording
    car_point_rcs_dbsm: tuple[float, float] = (-5.0, 10.0)   # bumper/corner/wheel/plate points (car 10-20 dBsm total)
    pole_spacing_m: tuple[float, float] = (8.0, 20.0)        # lamp posts / bollards along the aisle
    pole_rcs_dbsm: tuple[float, float] = (0.0, 8.0)          # metal post within the elevation beam
    wall_prob: float = 0.6                                   # a building wall or fence behind one row
    wall_spacing_m: float = 0.3                              # spacing of the wall's scatterer line (> lambda: diffuse)
    wall_rcs_dbsm: tuple[float, float] = (-12.0, -4.0)       # rough concrete/brick patch per point
    clutter_density_per_m2: float = 0.08                     # discrete ground clutter (cracks, drains, pebbles)
    clutter_rcs_dbsm: tuple[float, float] = (-30.0, -15.0)   # asphalt at grazing incidence
    mover_rate: float = 0.8                                  # mean number of movers per recording (Poisson)
    pedestrian_speed_m_s: tuple[float, float] = (0.6, 1.2)   # slow walking
    car_speed_m_s: tuple[float, float] = (0.5, 1.2)          # a car creeping through the lot
    stop_prob: float = 0.35                                  # share of ego segments standing still
    ego_speed_m_s: tuple[float, float] = (0.2, 1.3)          # ego creep speed; < 1.5 keeps static returns inside +-1.8 m/s
    ego_segment_s: tuple[float, float] = (6.0, 20.0)         # duration of one speed segment
    ego_lag_s: float = 2.0                                   # first-order speed response (gentle driving)
    speed_stream_prob: float = 0.75                          # a recording has a GPS/odometry speed stream
    speed_stream_noise_m_s: float = 0.05                     # GPS Doppler speed accuracy (1 sigma)
    speed_dropout_prob: float = 0.02                         # per-frame loss of a speed sample
    scintillation_db: float = 0.5                            # frame-to-frame RCS fluctuation (1 sigma, dB)
    max_range_fraction: float = 0.95                         # IF anti-alias filter cuts beat tones near fs
    min_range_m: float = 0.3                                 # closer points are inside the radome/bumper zone
    fov_deg: float = 60.0                                    # +-60 deg azimuth field of view (MMWCAS)

    def __post_init__(self) -> None:
        if not self.ego_speed_m_s[1] < 1.5:
            raise ValueError(f"SceneConfig.ego_speed_m_s upper bound must stay below 1.5 m/s (unambiguous +-1.8); "
                             f"got {self.ego_speed_m_s}")
        if not 0 <= self.stop_prob <= 1 or not 0 <= self.speed_stream_prob <= 1:
            raise ValueError(f"SceneConfig: probabilities must lie in [0, 1]; got stop_prob={self.stop_prob}, "
                             f"speed_stream_prob={self.speed_stream_prob}")
        if self.clutter_density_per_m2 < 0:
            raise ValueError("SceneConfig.clutter_density_per_m2 must be >= 0")


@dataclass(frozen=True)
class MountState:
    """Radar mounting: yaw/pitch of the boresight against the vehicle axis (rad), height (m)."""

    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    height_m: float = 0.5          # bumper-height sensor plate


@dataclass(frozen=True)
class CalibrationState:
    """Per-antenna complex gains of one recording (board calibration times drift) and ADC offsets.

    tx_gain   (n_tx_phys,) complex, indexed by physical TX (0-based)
    rx_gain   (n_rx,) complex
    dc_offset (n_rx,) complex ADC DC offset, counts
    noise_scale float multiplier of the thermal noise std (NF drift with temperature)
    """

    tx_gain: np.ndarray
    rx_gain: np.ndarray
    dc_offset: np.ndarray
    noise_scale: float = 1.0

    def channel_gain(self, geometry: CascadeGeometry) -> np.ndarray:
        """(C,) complex gain of each canonical virtual channel."""
        tx = np.asarray(geometry.tx_order) - 1
        return self.tx_gain[tx][geometry.channel_slot] * self.rx_gain[geometry.channel_rx]

    def channel_dc(self, geometry: CascadeGeometry) -> np.ndarray:
        """(C,) complex DC offset of each virtual channel (an RX property), counts."""
        return self.dc_offset[geometry.channel_rx]


def draw_board_calibration(geometry: CascadeGeometry, rng: np.random.Generator) -> CalibrationState:
    """The board's own uncalibrated state, shared by every recording of a campaign.

    RX gain spread 1 dB and TX 0.5 dB (1 sigma; AWR1243 channel-to-channel mismatch), arbitrary
    phases (cascade LO distribution and trace lengths are not calibrated out in raw captures).
    """
    n_tx = len(geometry.tx_az)
    tx = 10 ** (rng.normal(0, 0.5, n_tx) / 20) * np.exp(1j * rng.uniform(-np.pi, np.pi, n_tx))
    rx = 10 ** (rng.normal(0, 1.0, geometry.n_rx) / 20) * np.exp(1j * rng.uniform(-np.pi, np.pi, geometry.n_rx))
    return CalibrationState(tx, rx, np.zeros(geometry.n_rx, complex), 1.0)


def draw_calibration_drift(board: CalibrationState, geometry: CascadeGeometry, rng: np.random.Generator) -> CalibrationState:
    """A recording's calibration: board state plus temperature/reassembly drift.

    Gains drift 0.3 dB (RX) / 0.2 dB (TX), phases 6 deg per antenna plus 10 deg per device
    (LO synchronisation between cascaded chips), DC offsets 3 counts, noise figure 0.3 dB.
    """
    n_tx = board.tx_gain.size
    tx = board.tx_gain * 10 ** (rng.normal(0, 0.2, n_tx) / 20) * np.exp(1j * np.deg2rad(rng.normal(0, 6, n_tx)))
    dev_phase = np.deg2rad(rng.normal(0, 10, geometry.n_devices))
    rx_phase = np.deg2rad(rng.normal(0, 6, geometry.n_rx)) + dev_phase[np.arange(geometry.n_rx) // geometry.rx_per_device]
    rx = board.rx_gain * 10 ** (rng.normal(0, 0.3, geometry.n_rx) / 20) * np.exp(1j * rx_phase)
    dc = rng.normal(0, 3, geometry.n_rx) + 1j * rng.normal(0, 3, geometry.n_rx)
    noise_scale = float(10 ** (rng.normal(0, 0.3) / 20))
    return CalibrationState(tx, rx, dc, noise_scale)


def draw_mount_offsets(rng: np.random.Generator, sigma_deg: float = 0.3) -> MountState:
    """Mounting micro-offsets of one recording: yaw and pitch ~ N(0, 0.3 deg) (sensor-plate reassembly)."""
    return MountState(float(np.deg2rad(rng.normal(0, sigma_deg))), float(np.deg2rad(rng.normal(0, sigma_deg))))


# --------------------------------------------------------------------------------------------
# Ego motion
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EgoTrack:
    """Ego motion sampled at the frame times.

    time_s      (F,) frame times, s
    speed_m_s   (F,) true forward speed, m/s (>= 0)
    position_m  (F,) distance driven along the aisle, m
    stream_m_s  (F,) speed reported by the speed stream, m/s; NaN when unavailable
    """

    time_s: np.ndarray
    speed_m_s: np.ndarray
    position_m: np.ndarray
    stream_m_s: np.ndarray


def draw_ego_track(cfg: SceneConfig, n_frames: int, interval_s: float, rng: np.random.Generator) -> EgoTrack:
    """Piecewise creep/stop speed profile, smoothed by a first-order lag, integrated to position."""
    sub = 10
    dt = interval_s / sub
    t_fine = np.arange(n_frames * sub + 1) * dt
    target = np.empty_like(t_fine)
    t0 = 0.0
    while t0 <= t_fine[-1]:
        seg = rng.uniform(*cfg.ego_segment_s)
        v = 0.0 if rng.random() < cfg.stop_prob else rng.uniform(*cfg.ego_speed_m_s)
        target[(t_fine >= t0) & (t_fine < t0 + seg)] = v
        t0 += seg
    speed = np.empty_like(target)
    speed[0] = target[0]
    alpha = dt / (cfg.ego_lag_s + dt)
    for i in range(1, speed.size):
        speed[i] = speed[i - 1] + alpha * (target[i] - speed[i - 1])
    pos = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)])
    idx = np.arange(n_frames) * sub
    t = t_fine[idx]
    v = speed[idx]
    if rng.random() < cfg.speed_stream_prob:
        stream = np.maximum(v + rng.normal(0, cfg.speed_stream_noise_m_s, n_frames), 0.0)
        stream[rng.random(n_frames) < cfg.speed_dropout_prob] = np.nan
    else:
        stream = np.full(n_frames, np.nan)
        rng.normal(0, 1, n_frames), rng.random(n_frames)   # keep the draw count independent of availability
    return EgoTrack(t, v, pos[idx], stream)


# --------------------------------------------------------------------------------------------
# World scene
# --------------------------------------------------------------------------------------------
@dataclass
class Mover:
    """A pedestrian or slow car crossing the lot (world frame).

    start_xy (2,) m at time t_start; velocity_xy (2,) m/s; active in [t_start, t_end] s;
    offsets (M, 3) body-point offsets, m; rcs_m2 (M,); phase (M,) rad; limb (M,) bool (gait micro-Doppler)
    """

    kind: int
    start_xy: np.ndarray
    velocity_xy: np.ndarray
    t_start: float
    t_end: float
    offsets: np.ndarray
    rcs_m2: np.ndarray
    phase: np.ndarray
    limb: np.ndarray


@dataclass
class WorldScene:
    """Static scatterers and movers of one recording (world frame).

    points (N, 3) m; rcs_m2 (N,); phase (N,) reflection phase, rad; kind (N,) int8
    """

    points: np.ndarray
    rcs_m2: np.ndarray
    phase: np.ndarray
    kind: np.ndarray
    movers: list[Mover] = field(default_factory=list)

    @classmethod
    def from_points(cls, points, rcs_m2, kind=None, phase=None) -> "WorldScene":
        pts = np.atleast_2d(np.asarray(points, float))
        n = pts.shape[0]
        return cls(pts, np.broadcast_to(np.asarray(rcs_m2, float), (n,)).copy(),
                   np.zeros(n) if phase is None else np.asarray(phase, float),
                   np.zeros(n, np.int8) if kind is None else np.broadcast_to(np.asarray(kind, np.int8), (n,)).copy())


def _db(rng, lo_hi, n=None):
    return 10 ** (rng.uniform(*lo_hi, n) / 10)


def _car_points(rng, x_centre, side, aisle, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Scatterers of one perpendicularly parked car whose near end faces the aisle.

    side +1 (left row) or -1 (right row); returns (P, 3) points and (P,) RCS (m^2).
    """
    half_w = 0.9
    near = side * (aisle + rng.uniform(0.2, 0.6))          # bumper line
    far = near + side * cfg.car_length_m
    pts = [
        (x_centre, near, 0.5),                             # bumper centre / licence plate
        (x_centre - half_w, near + side * 0.1, 0.55),      # bumper corners
        (x_centre + half_w, near + side * 0.1, 0.55),
        (x_centre - half_w, near + side * 0.9, 0.35),      # wheel arches of the near axle
        (x_centre + half_w, near + side * 0.9, 0.35),
        (x_centre + rng.uniform(-0.6, 0.6), near + side * 1.5, 1.0),  # bonnet/windscreen edge
        (x_centre + rng.uniform(-0.9, 0.9), far - side * 0.9, 0.35),  # a far wheel through the underbody
    ]
    rcs = np.array([10 ** (rng.uniform(3, cfg.car_point_rcs_dbsm[1]) / 10)] +
                   list(_db(rng, (0.0, 7.0), 2)) + list(_db(rng, (-5.0, 3.0), 2)) +
                   list(_db(rng, (cfg.car_point_rcs_dbsm[0], 0.0), 2)))
    return np.array(pts, float), rcs


def draw_world(cfg: SceneConfig, track: EgoTrack, rng: np.random.Generator,
               site_rng: np.random.Generator | None = None) -> WorldScene:
    """A lot aisle covering the ego track plus the maximum range.

    Without ``site_rng`` every draw comes from ``rng`` (an independent lot per recording). With
    ``site_rng`` the static layout (aisle width, bay positions, the cars usually parked in each bay,
    poles, wall, ground clutter) comes from the shared site, and ``rng`` draws only what changes
    between captures of one session: which bays changed occupancy (``SITE_BAY_CHANGE_PROB``), a few
    centimetres of parking jitter, where along the aisle the ego vehicle starts, and the movers.
    Rad-R is a single-session recording in one private lot, so its captures share a site.
    """
    shared = site_rng is not None
    lay = site_rng if shared else rng
    # the site spans the longest track (200 frames x 0.3 s at <= 1.5 m/s = 90 m) plus the range
    x0 = -5.0
    x1 = (x0 + SITE_LENGTH_M) if shared else float(track.position_m[-1]) + 20.0
    start = rng.uniform(0.0, SITE_LENGTH_M - 25.0 - float(track.position_m[-1])) if shared else 0.0
    start = max(0.0, start)
    aisle = lay.uniform(*cfg.aisle_half_width_m)
    occ = lay.uniform(*cfg.occupancy)
    pts, rcs, kind = [], [], []
    for side in (+1, -1):
        offset = lay.uniform(0, cfg.parking_slot_m)
        for xc in np.arange(x0 + offset, x1, cfg.parking_slot_m):
            parked = lay.random() < occ
            car_rng = np.random.default_rng(lay.integers(2 ** 63)) if shared else rng
            if shared and rng.random() < SITE_BAY_CHANGE_PROB:
                parked = not parked                            # a car arrived or left between captures
                car_rng = rng
            if parked:
                jitter = rng.normal(0.0, 0.05) if shared else 0.0
                p, r = _car_points(car_rng, xc + jitter, side, aisle, cfg)
                pts.append(p), rcs.append(r), kind.append(np.full(len(r), KIND["car"]))
    # poles along the aisle edges
    x = x0 + lay.uniform(0, cfg.pole_spacing_m[1])
    while x < x1:
        side = lay.choice([-1, 1])
        y = side * (aisle + lay.uniform(-0.1, 0.3))
        pts.append(np.array([[x, y, 0.5], [x, y, 1.0]]))
        rcs.append(_db(lay, cfg.pole_rcs_dbsm, 2))
        kind.append(np.full(2, KIND["pole"]))
        x += lay.uniform(*cfg.pole_spacing_m)
    # a wall / fence behind one parking row
    if lay.random() < cfg.wall_prob:
        side = lay.choice([-1, 1])
        y = side * (aisle + cfg.car_length_m + lay.uniform(1.0, 3.0))
        xs = np.arange(x0, x1, cfg.wall_spacing_m) + lay.uniform(-0.05, 0.05, 1)
        n = xs.size
        pts.append(np.stack([xs, np.full(n, y) + lay.normal(0, 0.02, n), lay.uniform(0.2, 1.5, n)], axis=1))
        rcs.append(_db(lay, cfg.wall_rcs_dbsm, n))
        kind.append(np.full(n, KIND["wall"]))
    # ground clutter over the whole lot width (+-15 m)
    area = (x1 - x0) * 30.0
    n = lay.poisson(cfg.clutter_density_per_m2 * area)
    pts.append(np.stack([lay.uniform(x0, x1, n), lay.uniform(-15, 15, n), np.zeros(n)], axis=1))
    rcs.append(_db(lay, cfg.clutter_rcs_dbsm, n))
    kind.append(np.full(n, KIND["ground"]))
    points = np.concatenate(pts)
    points[:, 0] -= start                                      # the ego track starts at x = 0
    phases = (lay if shared else rng).uniform(-np.pi, np.pi, len(points))
    world = WorldScene(points, np.concatenate(rcs), phases, np.concatenate(kind).astype(np.int8))
    world.movers = _draw_movers(cfg, aisle, track, rng)
    return world


# Shared-site model (one lot, one session): site length along the aisle (m) and the chance that a
# bay's occupancy differs from the site's usual state in a given capture (cars come and go over a
# session of about an hour; a quarter of the bays turning over is typical of a private lot).
SITE_LENGTH_M = 120.0
SITE_BAY_CHANGE_PROB = 0.25


def _draw_movers(cfg, aisle, track: EgoTrack, rng) -> list[Mover]:
    """Movers that pass 3-12 m ahead of the ego vehicle at a random time of the recording."""
    movers = []
    duration = float(track.time_s[-1]) + 1e-9
    for _ in range(rng.poisson(cfg.mover_rate)):
        if rng.random() < 0.7:
            kind = KIND["pedestrian"]
            speed = rng.uniform(*cfg.pedestrian_speed_m_s)
            offsets = np.array([[0, 0, 1.1], [0, 0.15, 0.4], [0, -0.15, 0.4], [0, 0.25, 1.0], [0, -0.25, 1.0]])
            rcs = np.concatenate([_db(rng, (-5, 0), 1), _db(rng, (-12, -8), 2), _db(rng, (-15, -10), 2)])
            limb = np.array([False, True, True, True, True])
        else:
            kind = KIND["moving_car"]
            speed = rng.uniform(*cfg.car_speed_m_s)
            offsets = np.array([[0, 0, 0.5], [-0.9, 0, 0.55], [0.9, 0, 0.55], [-0.9, 0.8, 0.35], [0.9, 0.8, 0.35]])
            rcs = np.concatenate([_db(rng, (5, 10), 1), _db(rng, (0, 7), 2), _db(rng, (-5, 3), 2)])
            limb = np.zeros(5, bool)
        heading = rng.choice([np.pi / 2, -np.pi / 2, 0.0, np.pi]) + rng.normal(0, 0.2)
        vel = speed * np.array([np.cos(heading), np.sin(heading)])
        t_mid = rng.uniform(0, duration)
        ego_x = float(np.interp(t_mid, track.time_s, track.position_m))
        meet = np.array([ego_x + rng.uniform(3, 12), rng.uniform(-aisle, aisle)])   # where it is at t_mid
        half = rng.uniform(5, 15)
        t_start = t_mid - half
        start = meet - vel * half
        movers.append(Mover(kind, start, vel, t_start, t_mid + half, offsets, rcs,
                            rng.uniform(-np.pi, np.pi, len(rcs)), limb))
    return movers


# --------------------------------------------------------------------------------------------
# Observation: world -> radar-frame scatterers
# --------------------------------------------------------------------------------------------
def to_radar_frame(rel: np.ndarray, mount: MountState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Range, azimuth, elevation (m, rad, rad) of vehicle-frame offsets ``rel`` (N, 3) from the radar.

    The boresight is yawed by ``mount.yaw_rad`` (about z) and pitched by ``mount.pitch_rad``.
    """
    cy, sy = np.cos(mount.yaw_rad), np.sin(mount.yaw_rad)
    x = cy * rel[:, 0] + sy * rel[:, 1]
    y = -sy * rel[:, 0] + cy * rel[:, 1]
    z = rel[:, 2]
    cp, sp = np.cos(mount.pitch_rad), np.sin(mount.pitch_rad)
    x, z = cp * x + sp * z, -sp * x + cp * z
    r = np.sqrt(x * x + y * y + z * z)
    return r, np.arctan2(y, x), np.arcsin(np.clip(z / np.maximum(r, 1e-9), -1, 1))


def observe(world: WorldScene, ego_position_m: float, ego_speed_m_s: float, time_s: float, mount: MountState,
            profile: ChirpProfile, link: LinkBudget, cfg: SceneConfig, rng: np.random.Generator | None = None,
            max_scatterers: int | None = None) -> Scatterers:
    """Scatterers the radar sees at one frame.

    ego_position_m  distance driven along x (m); ego_speed_m_s forward speed (m/s); time_s frame time (s)
    rng             frame generator for scintillation and gait phase (None: no fluctuation)
    max_scatterers  keep the strongest returns when more are visible (compute bound; the dropped
                    ones are the weakest clutter, far below the noise after processing)
    """
    radar = np.array([ego_position_m, 0.0, mount.height_m])
    rel = world.points - radar
    vel = np.zeros_like(rel)
    rcs, phase, kind = world.rcs_m2, world.phase, world.kind
    parts_rel, parts_vel, parts_rcs, parts_phase, parts_kind = [rel], [vel], [rcs], [phase], [kind]
    # draw per-mover gait phases for every mover, so the draws do not depend on what is visible
    gait_phase = (np.zeros(len(world.movers)) if rng is None
                  else rng.uniform(-np.pi, np.pi, len(world.movers)))
    for m, g0 in zip(world.movers, gait_phase):
        if not m.t_start <= time_s <= m.t_end:
            continue
        centre = m.start_xy + m.velocity_xy * (time_s - m.t_start)
        heading = np.arctan2(m.velocity_xy[1], m.velocity_xy[0])
        c, s = np.cos(heading - np.pi / 2), np.sin(heading - np.pi / 2)
        off = m.offsets @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
        p = np.column_stack([centre[0] + off[:, 0], centre[1] + off[:, 1], off[:, 2]]) - radar
        v = np.tile(np.array([m.velocity_xy[0], m.velocity_xy[1], 0.0]), (len(off), 1))
        if m.limb.any():
            # gait micro-Doppler: legs/arms swing at +-60% of the walking speed at ~0.9 Hz
            gait = 2 * np.pi * 0.9 * time_s + g0
            swing = 0.6 * np.linalg.norm(m.velocity_xy) * np.sin(gait + np.pi * np.arange(len(off)))
            d3 = np.array([m.velocity_xy[0], m.velocity_xy[1], 0.0]) / max(np.linalg.norm(m.velocity_xy), 1e-9)
            v = v + (m.limb * swing)[:, None] * d3[None, :]
        parts_rel.append(p), parts_vel.append(v), parts_rcs.append(m.rcs_m2)
        parts_phase.append(m.phase), parts_kind.append(np.full(len(off), m.kind, np.int8))
    rel = np.concatenate(parts_rel)
    vel = np.concatenate(parts_vel)
    rcs = np.concatenate(parts_rcs)
    phase = np.concatenate(parts_phase)
    kind = np.concatenate(parts_kind)

    # scintillation drawn for every candidate point (before visibility), so a counterfactual mount
    # (misalignment) sees the same fluctuation of the same point
    scint = (np.ones(len(rcs)) if rng is None or cfg.scintillation_db <= 0
             else 10 ** (rng.normal(0, cfg.scintillation_db, len(rcs)) / 20))
    r, az, el = to_radar_frame(rel, mount)
    keep = ((r >= cfg.min_range_m) & (r <= cfg.max_range_fraction * profile.max_range_m)
            & (np.abs(az) <= np.deg2rad(cfg.fov_deg)))
    rel, vel, rcs, phase, kind, r, az, el, scint = (a[keep] for a in (rel, vel, rcs, phase, kind, r, az, el, scint))
    # radial speed from the vehicle-frame geometry: d . (v_point - v_ego) / |d|
    rel_v = vel - np.array([ego_speed_m_s, 0.0, 0.0])
    v_rad = np.einsum("ij,ij->i", rel, rel_v) / np.maximum(r, 1e-9)
    amp = link.amplitude_counts(profile, r, rcs, az, el) * scint
    if max_scatterers is not None and amp.size > max_scatterers:
        top = np.argsort(-amp, kind="stable")[:max_scatterers]
        top.sort()
        r, az, el, v_rad, amp, phase, kind = (a[top] for a in (r, az, el, v_rad, amp, phase, kind))
    return Scatterers(r, v_rad, az, el, amp * np.exp(1j * phase), kind)
