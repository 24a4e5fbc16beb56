"""The simulator: a mission configuration and its truth in, a detection list
out, as a Level-2 pipeline would deliver it.

The simulator calls the package's one forward model
(:func:`planck_bayes.model.geometry.transit` for phase and ordinate,
:func:`planck_bayes.model.photometry.disc_beam_response` for the amplitude) and
adds the noise of the paper's Section 5:

* star-tracker errors: the ring table reports the spin axis with a
  Gaussian error of ``noise.star_tracker_arcsec`` in each coordinate
  (longitude times cos latitude, and latitude), common to every detection
  of the ring; the detections themselves are made with the true axis;
* nutation: on each ring the spin axis is tilted by
  ``noise.nutation_arcsec`` towards the direction at phase
  ``psi_FRP + phi_ring`` about the spin axis, with ``phi_ring`` uniform in
  [0, 2 pi) and common to the ring (our model: the paper gives only the
  amplitude). It is linear in ``(A cos phi, A sin phi)`` per ring;
* amplitude noise: white, ``sigma_A`` from the detector's NET and the time
  a ring spends on a beam-sized patch (:func:`~planck_bayes.model.photometry.ring_noise`);
* phase noise: eq. (9), independent per detection;
* selection: detections with observed SNR below ``noise.snr_min`` are
  dropped, as a pipeline would.

Random draws come from child generators of ``SeedSequence(seed)``, one per
kind of draw, so the same seed gives the same bytes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.table import Table
from astropy.time import Time

from planck_bayes import __version__
from planck_bayes.mission import ephemeris as _eph
from planck_bayes._io import atomic_path
from planck_bayes.mission.config import Config
from planck_bayes.mission.focalplane import FocalPlane, load_focal_plane
from planck_bayes.model.geometry import (
    CalibrationParameters,
    lonlat_to_vector,
    mission_time,
    rotate_small,
    spin_frame,
    transit,
    vector_to_lonlat,
)
from planck_bayes.model.photometry import brightness_temperature, disc_beam_response, phase_error, ring_noise
from planck_bayes.mission.scanning import get_law
from planck_bayes.units import ARCSEC, DEG

__all__ = [
    "MissionGeometry",
    "Truth",
    "Simulation",
    "mission_geometry",
    "make_truth",
    "PreparedMission",
    "prepare",
    "simulate",
    "read_simulation",
    "find_transits",
    "transit_labels",
    "DETECTION_COLUMNS",
]

DETECTION_COLUMNS = (
    "ring", "mjd_tdb", "detector", "channel_ghz", "planet",
    "phase_deg", "phase_err_arcsec", "amplitude_k", "amplitude_err_k", "snr",
)

# Candidates below this true SNR cannot reach snr_min: it would take a
# fluctuation of more than 10 sigma of the amplitude noise.
_SNR_MARGIN = 10.0
# A (ring, planet) pair is examined when the planet is within this angle
# of the FRP's scan circle (focal plane ~5 deg plus beams).
_COARSE_BAND = 8.0 * DEG


@dataclass(frozen=True)
class MissionGeometry:
    """Everything about a mission that does not depend on the noise.

    Attributes
    ----------
    config : Config
    focal_plane : FocalPlane
    rings : ndarray of int, shape (n_rings,)
    jd_tdb : ndarray, shape (n_rings,)
        Mid-ring epochs (TDB Julian dates).
    spin_axis : ndarray, shape (n_rings, 3)
        Nominal (true) spin axis, ecliptic unit vectors.
    planets : tuple of str
    planet_vectors : ndarray, shape (n_planets, n_rings, 3)
        Apparent planet directions at mid-ring.
    planet_radius : ndarray, shape (n_planets, n_rings) [rad]
        Angular radius of each planet's disc.
    """

    config: Config
    focal_plane: FocalPlane
    rings: np.ndarray
    jd_tdb: np.ndarray
    spin_axis: np.ndarray
    planets: tuple
    planet_vectors: np.ndarray
    planet_radius: np.ndarray

    @property
    def ring_max(self) -> int:
        return int(self.config.mission.n_rings - 1)

    @property
    def boresight(self) -> float:
        return self.config.mission.boresight_deg * DEG


def _focal_plane_for(config: Config) -> FocalPlane:
    m = config.mission
    fp = load_focal_plane(m.focal_plane or None)
    detectors = None if m.detectors == "all" else list(m.detectors)
    channels = None if m.channels == "all" else list(m.channels)
    if detectors is not None or channels is not None:
        fp = fp.select(detectors=detectors, channels=channels)
    return fp


def mission_geometry(config: Config, *, focal_plane: FocalPlane | None = None) -> MissionGeometry:
    """Ephemeris, scanning law and focal plane of a mission.

    Raises
    ------
    InputError
        Unknown planet, detector or strategy; dates outside DE421.
    """
    m = config.mission
    fp = _focal_plane_for(config) if focal_plane is None else focal_plane
    rings = np.arange(m.n_rings)
    start = config.start_time
    epochs = start + (rings + 0.5) * m.ring_hours * u.hour
    jd_tdb = _eph.to_jd_tdb(epochs)
    observer = _eph.L2Observer(distance_km=m.observer_distance_km)
    lambda0 = (float(_eph.sun_longitude(start, observer=observer)) + 180.0) * DEG
    s = config.scanning
    law = get_law(m.strategy, theta_arcmin=s.theta_arcmin, amplitude_deg=s.amplitude_deg,
                  n_s=s.n_s, n_p=s.n_p)
    lon, lat = law.spin_axis(rings, lambda0)
    planets = tuple(p.lower() for p in m.planets)
    vectors, dist_au = _eph.apparent_vectors(
        planets, jd_tdb, aberration=m.aberration, observer=observer
    )
    radius = np.stack([0.5 * _eph.angular_diameter(p, d) for p, d in zip(planets, dist_au)])
    return MissionGeometry(
        config=config, focal_plane=fp, rings=rings, jd_tdb=jd_tdb,
        spin_axis=lonlat_to_vector(lon, lat), planets=planets,
        planet_vectors=vectors, planet_radius=radius,
    )


@dataclass(frozen=True)
class Truth:
    """The true parameters of a simulation, kept apart from the observations.

    Attributes
    ----------
    calibration : CalibrationParameters
    detectors : ndarray of str, shape (n_det,)
    dx, dy : ndarray, shape (n_det,) [rad]
        Detector offsets from nominal, nominal scan / cross-scan frame.
    star_tracker : ndarray, shape (n_rings, 2) [rad]
        Reported minus true spin axis: (dlon cos lat, dlat).
    nutation_phase : ndarray, shape (n_rings,) [rad]
    """

    calibration: CalibrationParameters
    detectors: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    star_tracker: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    nutation_phase: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def offsets_arcsec(self) -> dict:
        """``{detector: (dx_arcsec, dy_arcsec)}``."""
        return {
            str(n): (float(a / ARCSEC), float(b / ARCSEC))
            for n, a, b in zip(self.detectors, self.dx, self.dy)
        }


def _seeds(seed):
    """Independent streams: detector offsets, star tracker, nutation, detections."""
    if isinstance(seed, np.random.SeedSequence):
        # a fresh copy: spawning must not depend on what was spawned before
        ss = np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key)
    else:
        ss = np.random.SeedSequence(seed)
    return [np.random.default_rng(s) for s in ss.spawn(4)]


def make_truth(config: Config, focal_plane: FocalPlane) -> Truth:
    """The truth of ``config`` (calibration and detector offsets)."""
    t = config.truth
    calibration = CalibrationParameters.from_arcsec(
        psi_ref0=t.psi_ref0_arcsec, psi_ref1=t.psi_ref1_arcsec,
        alpha_frp0=t.alpha_frp0_arcsec, alpha_frp1=t.alpha_frp1_arcsec,
        rho0=t.rho0_arcsec, rho1=t.rho1_arcsec,
    )
    n = len(focal_plane)
    dx = np.zeros(n)
    dy = np.zeros(n)
    if "focal-length" in t.detector_offsets:
        dx += t.focal_length_fraction * focal_plane.x
        dy += t.focal_length_fraction * focal_plane.y
    for name, ox, oy in t.offsets:
        k = focal_plane.index(name)
        dx[k] += ox * ARCSEC
        dy[k] += oy * ARCSEC
    rng = _seeds(config.seed)[0]
    if "random" in t.detector_offsets:
        d = rng.standard_normal((n, 2)) * t.offset_sigma_arcsec * ARCSEC
        dx += d[:, 0]
        dy += d[:, 1]
    return Truth(calibration=calibration, detectors=np.asarray(focal_plane.names), dx=dx, dy=dy)


@dataclass
class Simulation:
    """A simulated mission: observations (detections, rings) and truth.

    Attributes
    ----------
    detections : astropy.table.Table
        One row per detection, columns :data:`DETECTION_COLUMNS`.
    rings : astropy.table.Table
        One row per ring: ring, mjd_tdb, spin_lon_deg, spin_lat_deg (the
        spin axis as the star tracker reports it).
    truth : Truth
    config : Config
    """

    detections: Table
    rings: Table
    truth: Truth
    config: Config

    def write(self, path) -> list[Path]:
        """Write ``PATH`` (detections), ``PATH.rings.ecsv`` and
        ``PATH.truth.ecsv`` atomically; return the paths written."""
        path = Path(path)
        stem = path.with_suffix("") if path.suffix == ".ecsv" else path
        det_path = stem.with_suffix(".ecsv")
        ring_path = Path(f"{stem}.rings.ecsv")
        truth_path = Path(f"{stem}.truth.ecsv")
        meta = _common_meta(self.config)
        det = self.detections.copy(copy_data=False)
        det.meta = dict(meta, kind="detections", rings_file=ring_path.name, truth_file=truth_path.name)
        rings = self.rings.copy(copy_data=False)
        rings.meta = dict(meta, kind="rings")
        truth = _truth_table(self.truth, self.rings["ring"])
        truth.meta = dict(meta, kind="truth", **_truth_meta(self.truth))
        for table, p in ((det, det_path), (rings, ring_path), (truth, truth_path)):
            _atomic_write_table(table, p)
        return [det_path, ring_path, truth_path]


def _common_meta(config: Config) -> dict:
    return {
        "package": "planck_bayes",
        "version": __version__,
        "seed": int(config.seed),
        "config": json.loads(json.dumps(config.to_dict())),
    }


def _truth_meta(truth: Truth) -> dict:
    return {
        "calibration_arcsec": truth.calibration.as_arcsec(),
        "detector_offsets_arcsec": {k: list(v) for k, v in truth.offsets_arcsec().items()},
    }


def _truth_table(truth: Truth, rings) -> Table:
    t = Table()
    t["ring"] = np.asarray(rings, dtype=np.int32)
    t["star_tracker_dlon_cosb_arcsec"] = truth.star_tracker[:, 0] / ARCSEC
    t["star_tracker_dlat_arcsec"] = truth.star_tracker[:, 1] / ARCSEC
    t["nutation_phase_deg"] = truth.nutation_phase / DEG
    return t


def _atomic_write_table(table: Table, path: Path) -> None:
    """Write an ECSV next to ``path``, then rename: never a half file."""
    with atomic_path(path, ".tmp") as tmp:
        table.write(tmp, format="ascii.ecsv", overwrite=True)


@dataclass(frozen=True)
class PreparedMission:
    """What a Monte Carlo shares between realisations: the geometry, the
    truth's deterministic part and the (ring, detector, planet) candidates.

    Build it with :func:`prepare`."""

    config: Config
    geometry: MissionGeometry
    truth: Truth
    candidates: dict


def prepare(config: Config, *, truth: Truth | None = None) -> PreparedMission:
    """Geometry, truth and candidate crossings of ``config``, noise apart.

    Parameters
    ----------
    config : Config
    truth : Truth, optional
        Overrides the truth built from ``config.truth`` (and its seed).
    """
    geo = mission_geometry(config)
    truth = make_truth(config, geo.focal_plane) if truth is None else truth
    cand = _candidates(geo, truth, config.noise.snr_min - _SNR_MARGIN)
    return PreparedMission(config=config, geometry=geo, truth=truth, candidates=cand)


def simulate(config: Config, *, prepared: PreparedMission | None = None,
             noise_seed=None) -> Simulation:
    """Simulate the detection list of a mission.

    Parameters
    ----------
    config : Config
        The mission, noise and truth; ``config.seed`` seeds every draw.
    prepared : PreparedMission, optional
        :func:`prepare` of ``config``, shared by Monte Carlo realisations.
    noise_seed : int or numpy.random.SeedSequence, optional
        Seeds the noise (star tracker, nutation, amplitudes, phases)
        instead of ``config.seed``; the truth stays that of
        ``config.seed``. Monte Carlo realisations pass children of
        ``SeedSequence.spawn``.

    Returns
    -------
    Simulation
    """
    prep = prepare(config) if prepared is None else prepared
    geo = prep.geometry
    fp = geo.focal_plane
    truth = prep.truth
    noise = config.noise
    _, rng_st, rng_nut, rng_det = _seeds(config.seed if noise_seed is None else noise_seed)
    n_rings = len(geo.rings)

    # ring-level errors, drawn for every ring whatever is detected
    star_tracker = rng_st.standard_normal((n_rings, 2)) * noise.star_tracker_arcsec * ARCSEC
    nutation_phase = rng_nut.uniform(0.0, 2.0 * np.pi, n_rings)
    truth = Truth(truth.calibration, truth.detectors, truth.dx, truth.dy, star_tracker, nutation_phase)

    cand = prep.candidates
    ring, det, ip = cand["ring"], cand["det"], cand["planet"]
    s = geo.spin_axis[ring]
    q = geo.planet_vectors[ip, ring]
    psi_ref, d_alpha, rho = truth.calibration.at(mission_time(ring, geo.ring_max))
    x = fp.x[det] + truth.dx[det]
    y = fp.y[det] + truth.dy[det]
    kwargs = dict(boresight=geo.boresight + d_alpha, roll=rho)
    # nutation: tilt the body by A towards phase psi_FRP + phi_ring
    if noise.nutation_arcsec > 0:
        phase0, _ = transit(s, q, x, y, **kwargs)
        e_n, e_t = spin_frame(s)
        ang = phase0 + nutation_phase[ring]
        towards = np.cos(ang)[:, None] * e_n + np.sin(ang)[:, None] * e_t
        tilt = noise.nutation_arcsec * ARCSEC * np.cross(s, towards)
        q = rotate_small(q, -tilt)
    phase, eta = transit(s, q, x, y, psi_ref=psi_ref, **kwargs)

    sigma_b = fp.sigma_beam[det]
    alpha_d = geo.boresight + d_alpha + y  # opening angle for the scan speed (first order)
    t_b = np.empty(len(ring))
    table = config.brightness_table()
    for k, planet in enumerate(geo.planets):
        sel = ip == k
        t_b[sel] = brightness_temperature(planet, fp.channel_ghz[det[sel]], table)
    signal = disc_beam_response(eta, geo.planet_radius[ip, ring], sigma_b, t_b)
    sigma_a = ring_noise(fp.net_k_sqrt_s[det], fp.fwhm[det], alpha_d,
                         n_circles=noise.n_circles, spin_rpm=noise.spin_rpm)
    z = rng_det.standard_normal((len(ring), 2))
    amplitude = signal + sigma_a * z[:, 0]
    snr = amplitude / sigma_a
    sigma_phase = phase_error(np.maximum(snr, 1e-300), sigma_b, sigma_nu=noise.sigma_nu_arcsec * ARCSEC,
                              coefficient=noise.phase_coefficient) / np.sin(alpha_d)
    phase_obs = np.mod(phase + sigma_phase * z[:, 1], 2.0 * np.pi)
    keep = snr >= noise.snr_min

    det_table = Table()
    det_table["ring"] = ring[keep].astype(np.int32)
    det_table["mjd_tdb"] = geo.jd_tdb[ring[keep]] - 2400000.5
    det_table["detector"] = np.asarray(fp.names)[det[keep]]
    det_table["channel_ghz"] = fp.channel_ghz[det[keep]].astype(np.int32)
    det_table["planet"] = np.asarray(geo.planets)[ip[keep]]
    det_table["phase_deg"] = phase_obs[keep] / DEG
    det_table["phase_err_arcsec"] = sigma_phase[keep] / ARCSEC
    det_table["amplitude_k"] = amplitude[keep]
    det_table["amplitude_err_k"] = sigma_a[keep]
    det_table["snr"] = snr[keep]
    for name, unit in (("phase_deg", "deg"), ("phase_err_arcsec", "arcsec"),
                       ("amplitude_k", "K"), ("amplitude_err_k", "K"), ("mjd_tdb", "d")):
        det_table[name].unit = unit

    ring_table = _ring_table(geo, star_tracker)
    return Simulation(detections=det_table, rings=ring_table, truth=truth, config=config)


def _ring_table(geo: MissionGeometry, star_tracker) -> Table:
    lon, lat = vector_to_lonlat(geo.spin_axis)
    t = Table()
    t["ring"] = geo.rings.astype(np.int32)
    t["mjd_tdb"] = geo.jd_tdb - 2400000.5
    t["spin_lon_deg"] = np.mod(lon + star_tracker[:, 0] / np.cos(lat), 2 * np.pi) / DEG
    t["spin_lat_deg"] = (lat + star_tracker[:, 1]) / DEG
    t["mjd_tdb"].unit = "d"
    t["spin_lon_deg"].unit = "deg"
    t["spin_lat_deg"].unit = "deg"
    return t


def _candidates(geo: MissionGeometry, truth: Truth, snr_floor: float) -> dict:
    """(ring, detector, planet) triples that may give a detection.

    First the (ring, planet) pairs with the planet within
    ``_COARSE_BAND`` of the FRP's scan circle, then, for every detector,
    the exact noise-free SNR; the triples with SNR above ``snr_floor`` are
    returned, sorted by planet, ring and detector.
    """
    fp = geo.focal_plane
    cos_a = np.einsum("prk,rk->pr", geo.planet_vectors, geo.spin_axis)
    alpha_p = np.arccos(np.clip(cos_a, -1.0, 1.0))
    ip, ring = np.nonzero(np.abs(alpha_p - geo.boresight) < _COARSE_BAND)
    n_det = len(fp)
    ip = np.repeat(ip, n_det)
    ring = np.repeat(ring, n_det)
    det = np.tile(np.arange(n_det), len(ring) // max(n_det, 1))
    s = geo.spin_axis[ring]
    q = geo.planet_vectors[ip, ring]
    _, d_alpha, rho = truth.calibration.at(mission_time(ring, geo.ring_max))
    x = fp.x[det] + truth.dx[det]
    y = fp.y[det] + truth.dy[det]
    _, eta = transit(s, q, x, y, boresight=geo.boresight + d_alpha, roll=rho)
    # loose bound on |eta| first (nutation and star tracker move eta by
    # arcsec; the floor is 10 sigma below the threshold)
    t_b = np.zeros(len(ring))
    table = geo.config.brightness_table()
    for k, planet in enumerate(geo.planets):
        sel = ip == k
        t_b[sel] = brightness_temperature(planet, fp.channel_ghz[det[sel]], table)
    signal = disc_beam_response(np.abs(eta) - 10 * ARCSEC, geo.planet_radius[ip, ring],
                                fp.sigma_beam[det], t_b)
    sigma_a = ring_noise(fp.net_k_sqrt_s[det], fp.fwhm[det], geo.boresight + y,
                         n_circles=geo.config.noise.n_circles, spin_rpm=geo.config.noise.spin_rpm)
    keep = signal / sigma_a > snr_floor
    return {"ring": ring[keep], "det": det[keep], "planet": ip[keep]}


def read_simulation(path) -> Simulation:
    """Read back what :meth:`Simulation.write` wrote.

    Raises
    ------
    InputError
        A missing or malformed file (naming the file, column or row).
    """
    from planck_bayes.detections.files import read_detections, read_ecsv

    det = read_detections(path)
    base = Path(path).parent
    ring_path = base / det.meta.get("rings_file", Path(path).stem + ".rings.ecsv")
    truth_path = base / det.meta.get("truth_file", Path(path).stem + ".truth.ecsv")
    rings = read_ecsv(ring_path, what="rings", required=("ring", "mjd_tdb", "spin_lon_deg",
                                                         "spin_lat_deg"))
    config = Config.from_dict(det.meta.get("config", {}), source=f"{path}: config")
    truth = None
    if truth_path.exists():
        tt = read_ecsv(truth_path, what="truth", required=("ring",))
        cal = CalibrationParameters.from_arcsec(**tt.meta["calibration_arcsec"])
        offs = tt.meta["detector_offsets_arcsec"]
        names = np.array(list(offs), dtype=str)
        dxy = np.array([offs[n] for n in names], dtype=float).reshape(-1, 2) * ARCSEC
        st = np.stack([tt["star_tracker_dlon_cosb_arcsec"], tt["star_tracker_dlat_arcsec"]], axis=1)
        truth = Truth(cal, names, dxy[:, 0], dxy[:, 1], np.asarray(st) * ARCSEC,
                      np.asarray(tt["nutation_phase_deg"]) * DEG)
    return Simulation(detections=det, rings=rings, truth=truth, config=config)


def transit_labels(rings, planets, *, max_gap_rings: int = 720):
    """Label each detection with the planetary transit it belongs to.

    A transit is a run of rings with detections of one planet, with no gap
    longer than ``max_gap_rings`` (default 30 days of hourly rings; the
    focal plane is crossed in about a week, successive transits of a
    planet are months apart).

    Parameters
    ----------
    rings : array_like of int, shape (N,)
    planets : array_like of str, shape (N,)

    Returns
    -------
    labels : ndarray of int, shape (N,)
        Transit number of each detection, numbered by first ring.
    """
    rings = np.asarray(rings)
    planets = np.asarray(planets).astype(str)
    labels = np.empty(len(rings), dtype=np.int64)
    firsts = []
    for planet in np.unique(planets):
        idx = np.nonzero(planets == planet)[0]
        order = idx[np.argsort(rings[idx], kind="stable")]
        r = rings[order]
        chunk = np.concatenate([[0], np.cumsum(np.diff(r) > max_gap_rings)])
        for c in np.unique(chunk):
            members = order[chunk == c]
            firsts.append((int(r[chunk == c][0]), str(planet), members))
    firsts.sort(key=lambda f: (f[0], f[1]))
    for k, (_, _, members) in enumerate(firsts):
        labels[members] = k
    return labels


def find_transits(detections: Table, *, max_gap_rings: int = 720) -> list[dict]:
    """The planetary transits of the focal plane in a detection list.

    See :func:`transit_labels` for what makes a transit.

    Returns
    -------
    list of dict
        Sorted by first ring, with keys planet, start and end (ISO dates of
        the first and last ring), first_ring, last_ring, n_rings (rings
        with at least one detection) and n_detections.
    """
    rings = np.asarray(detections["ring"])
    planets = np.asarray(detections["planet"]).astype(str)
    mjd = np.asarray(detections["mjd_tdb"])
    labels = transit_labels(rings, planets, max_gap_rings=max_gap_rings)
    out = []
    for k in range(labels.max() + 1 if len(labels) else 0):
        sel = labels == k
        r, m = rings[sel], mjd[sel]
        first, last = np.argmin(r), np.argmax(r)
        out.append({
            "planet": str(planets[sel][0]),
            "start": Time(m[first], format="mjd", scale="tdb").utc.iso[:10],
            "end": Time(m[last], format="mjd", scale="tdb").utc.iso[:10],
            "first_ring": int(r[first]),
            "last_ring": int(r[last]),
            "n_rings": int(len(np.unique(r))),
            "n_detections": int(sel.sum()),
        })
    return out
