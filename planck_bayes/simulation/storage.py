"""A simulation on disk: the detection list, the ring table and the truth as
three ECSV files, written atomically and read back.

``PATH.ecsv`` holds the detections (columns :data:`DETECTION_COLUMNS`,
the configuration in its metadata), ``PATH.rings.ecsv`` the ring table
(:data:`~planck_bayes.mission.rings.RING_COLUMNS`) and
``PATH.truth.ecsv`` the truth (per-ring perturbations as columns, the
calibration and detector offsets in the metadata). The first two are all
an estimator reads; a real data set provides the same two.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from astropy.table import Table

from planck_bayes import __version__
from planck_bayes._io import atomic_path, companion
from planck_bayes.detections.dataset import Dataset
from planck_bayes.errors import InputError
from planck_bayes.config import Config
from planck_bayes.mission.rings import RING_COLUMNS
from planck_bayes.model.geometry import CalibrationParameters
from planck_bayes.simulation.truth import TrueBeams, Truth
from planck_bayes.units import ARCSEC, DEG

__all__ = ["Simulation", "read_simulation", "simulation_paths", "DETECTION_COLUMNS"]

DETECTION_COLUMNS = (
    "ring", "mjd_tdb", "detector", "channel_ghz", "planet",
    "phase_deg", "phase_err_arcsec", "amplitude_k", "amplitude_err_k", "snr",
)


@dataclass
class Simulation(Dataset):
    """A data set on disk as the simulator writes it (:class:`Dataset`:
    detections, rings, config, truth -- None when the truth file is not
    there), and its writing.

    Attributes
    ----------
    detections : astropy.table.Table
        One row per detection, columns :data:`DETECTION_COLUMNS`.
    rings : astropy.table.Table
        One row per ring: ring, mjd_tdb, spin_lon_deg, spin_lat_deg (the
        spin axis as the star tracker reports it).
    config : Config
    truth : Truth or None
    """

    def write(self, path) -> list[Path]:
        """Write the detections, the ring table and the truth atomically
        (names: :func:`simulation_paths`); return the paths written."""
        det_path, ring_path, truth_path = simulation_paths(path)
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


def simulation_paths(path) -> tuple[Path, Path, Path]:
    """The three files of a simulation written to ``path``: ``path`` itself
    (``.ecsv`` added when it has no suffix) and its companions
    (:func:`planck_bayes._io.companion`): ``out.ecsv`` or ``out.txt`` ->
    ``out.rings.ecsv`` and ``out.truth.ecsv``."""
    path = Path(path)
    det = path if path.suffix else path.with_name(path.name + ".ecsv")
    return det, companion(det, "rings", ".ecsv"), companion(det, "truth", ".ecsv")


def _common_meta(config: Config) -> dict:
    return {
        "package": "planck_bayes",
        "version": __version__,
        "seed": int(config.seed),
        "config": json.loads(json.dumps(config.to_dict())),
    }


def _truth_meta(truth: Truth) -> dict:
    meta = {
        "calibration_arcsec": truth.calibration.as_arcsec(),
        "detector_offsets_arcsec": {k: list(v) for k, v in truth.offsets_arcsec().items()},
    }
    if truth.drift.size:  # only with a non-linear drift: default files unchanged
        meta["drift_arcsec"] = (truth.drift / ARCSEC).tolist()
    if truth.beams is not None:  # only with [beams] effects: default files unchanged
        meta["true_beams"] = truth.beams.as_dict(truth.detectors)
    return meta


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


def read_simulation(path) -> Simulation:
    """Read back what :meth:`Simulation.write` wrote.

    Raises
    ------
    InputError
        A missing or malformed file (naming the file, column or row); a
        detection file without its configuration; a truth file without
        its calibration or offsets; duplicated detections, or a channel
        that disagrees with its detector
        (:func:`~planck_bayes.detections.files.check_detections`).
    """
    from planck_bayes.detections.files import _rows, check_detections, read_ecsv
    from planck_bayes.mission.focalplane_io import focal_plane_of

    det = read_ecsv(path, what="detections")
    _, ring_default, truth_default = simulation_paths(path)
    base = Path(path).parent
    ring_path = base / det.meta.get("rings_file", ring_default.name)
    truth_path = base / det.meta.get("truth_file", truth_default.name)
    if not isinstance(det.meta.get("config"), dict):
        raise InputError(f"{path}: metadata", "config", "missing: a detection file carries its "
                         "mission's configuration (as `planck-bayes simulate` writes it)")
    config = Config.from_dict(det.meta["config"], source=f"{path}: config")
    check_detections(det, source=str(path), focal_plane=focal_plane_of(config))
    rings = read_ecsv(ring_path, what="rings", required=RING_COLUMNS)
    n_rings = config.mission.n_rings
    beyond = np.asarray(det["ring"]) >= n_rings
    if not config.attitude.file and beyond.any():
        raise InputError(f"{path}: column ring, rows {_rows(beyond)}",
                         int(np.asarray(det["ring"])[beyond][0]),
                         f"beyond the mission's {n_rings} rings (metadata config mission.n_rings): "
                         f"the detections and their metadata do not belong together")
    truth = _read_truth(truth_path) if truth_path.exists() else None
    if truth is not None and len(truth.star_tracker) != len(rings):
        raise InputError(f"{truth_path}: rows", len(truth.star_tracker),
                         f"the truth has a row per ring, and the ring table {ring_path.name} has "
                         f"{len(rings)}: the truth file is cut short, or of another simulation")
    return Simulation(detections=det, rings=rings, truth=truth, config=config)


_TRUTH_META = ("calibration_arcsec", "detector_offsets_arcsec")
_TRUTH_COLUMNS = ("ring", "star_tracker_dlon_cosb_arcsec", "star_tracker_dlat_arcsec",
                  "nutation_phase_deg")


def _read_truth(truth_path: Path) -> Truth:
    from planck_bayes.detections.files import read_ecsv

    tt = read_ecsv(truth_path, what="truth", required=_TRUTH_COLUMNS)
    for key in _TRUTH_META:
        if not isinstance(tt.meta.get(key), dict):
            raise InputError(f"{truth_path}: metadata", key, "missing (the truth file of "
                             "`planck-bayes simulate`; delete the file if there is no truth)")
    try:
        cal = CalibrationParameters.from_arcsec(**tt.meta["calibration_arcsec"])
        offs = tt.meta["detector_offsets_arcsec"]
        names = np.array(list(offs), dtype=str)
        dxy = np.array([offs[n] for n in names], dtype=float).reshape(-1, 2) * ARCSEC
    except (TypeError, ValueError) as exc:
        raise InputError(f"{truth_path}: metadata", "calibration_arcsec, detector_offsets_arcsec",
                         f"malformed ({exc})") from None
    st = np.stack([tt["star_tracker_dlon_cosb_arcsec"], tt["star_tracker_dlat_arcsec"]], axis=1)
    beams = tt.meta.get("true_beams")
    return Truth(cal, names, dxy[:, 0], dxy[:, 1], np.asarray(st) * ARCSEC,
                 np.asarray(tt["nutation_phase_deg"]) * DEG,
                 None if beams is None else TrueBeams.from_dict(beams, names),
                 np.asarray(tt.meta.get("drift_arcsec", np.zeros((3, 0))), float).reshape(3, -1)
                 * ARCSEC)
