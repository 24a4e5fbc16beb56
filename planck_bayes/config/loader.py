"""The whole configuration (:class:`Config`): its sections assembled,
checked against each other, read from TOML and written back
(:func:`load_config`; the layout: :mod:`planck_bayes.config`)."""

from __future__ import annotations

import dataclasses
import functools
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import astropy.units as u
import erfa
from astropy.time import Time

from planck_bayes.config.inference import PriorsConfig, SamplingConfig, ValidationConfig
from planck_bayes.config.instrument import (BeamsConfig, DriftConfig, NoiseConfig, TodConfig,
                                            TruthConfig)
from planck_bayes.config.mission import (DE421_END, DE421_START, AttitudeConfig, BrightnessConfig,
                                         FocalPlaneConfig, MissionConfig, OrbitConfig,
                                         ScanningConfig)
from planck_bayes.config.constraints import check_section
from planck_bayes.errors import InputError
from planck_bayes.mission.ephemeris import PLANETS

__all__ = ["Config", "load_config"]


_SECTIONS = {
    "mission": MissionConfig,
    "scanning": ScanningConfig,
    "noise": NoiseConfig,
    "truth": TruthConfig,
    "focal_plane": FocalPlaneConfig,
    "brightness": BrightnessConfig,
    "beams": BeamsConfig,
    "drift": DriftConfig,
    "priors": PriorsConfig,
    "sampling": SamplingConfig,
    "validation": ValidationConfig,
    "attitude": AttitudeConfig,
    "orbit": OrbitConfig,
    "tod": TodConfig,
}
_OPTIONAL_SECTIONS = ("attitude", "orbit", "tod")  # written only when not the defaults


#: Keys written by :meth:`Config.to_dict` only when not at their defaults.
_QUIET_DEFAULTS = {
    "noise": ("star_tracker_corr_arcsec", "star_tracker_corr_rings", "gain_drift_percent",
              "gain_drift_per", "planet_at_crossing"),
    "priors": ("hyper_widths", "width_log_sd", "width_nodes", "amplitude_floor_percent",
               "ring_gain_percent"),
    "scanning": ("law", "spin_sun_angle_deg", "precession_period_min", "spin_rpm",
                 "precession_phase_deg", "spin_phase_deg"),
}


def _plain(v):
    return list(v) if isinstance(v, tuple) else v


@dataclass(frozen=True)
class Config:
    """A whole configuration. Build it with :func:`load_config` or
    :meth:`from_dict`; change it with :meth:`override`."""

    seed: int = 20080701
    mission: MissionConfig = field(default_factory=MissionConfig)
    scanning: ScanningConfig = field(default_factory=ScanningConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    truth: TruthConfig = field(default_factory=TruthConfig)
    focal_plane: FocalPlaneConfig = field(default_factory=FocalPlaneConfig)
    brightness: BrightnessConfig = field(default_factory=BrightnessConfig)
    beams: BeamsConfig = field(default_factory=BeamsConfig)
    drift: DriftConfig = field(default_factory=DriftConfig)
    priors: PriorsConfig = field(default_factory=PriorsConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    attitude: AttitudeConfig = field(default_factory=AttitudeConfig)
    orbit: OrbitConfig = field(default_factory=OrbitConfig)
    tod: TodConfig = field(default_factory=TodConfig)

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "configuration") -> "Config":
        """Validate a nested dict (as from TOML) into a Config.

        Raises
        ------
        InputError
            Unknown section or key, wrong type, or a value out of range.
        """
        if not isinstance(data, dict):
            raise InputError(source, data, "must be a table")
        unknown = set(data) - {"seed", *_SECTIONS}
        if unknown:
            key = sorted(unknown)[0]
            raise InputError(f"{source}: {key}", data[key], "unknown key or section")
        kwargs = {}
        if "seed" in data:
            kwargs["seed"] = _coerce(f"{source}: seed", data["seed"], 0)
        for name, klass in _SECTIONS.items():
            section = data.get(name, {})
            if not isinstance(section, dict):
                raise InputError(f"{source}: {name}", section, "must be a table")
            kwargs[name] = _build_section(klass, section, f"{source}: {name}")
        config = cls(**kwargs)
        config.validate(source=source)
        return config

    def to_dict(self) -> dict:
        """Plain nested dict (TOML/JSON-safe)."""
        out = {"seed": self.seed}
        for name in _SECTIONS:
            section = dataclasses.asdict(getattr(self, name))
            out[name] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in section.items()}
        out["truth"]["offsets"] = {n: [dx, dy] for n, dx, dy in self.truth.offsets}
        out["brightness"] = {p: {str(c): t for c, t in getattr(self.brightness, p)}
                             for p in PLANETS}
        for name in _OPTIONAL_SECTIONS:  # files without them stay as they were
            if getattr(self, name) == _SECTIONS[name]():
                del out[name]
        if self.focal_plane.is_default:
            del out["focal_plane"]  # files without a focal-plane file stay as they were
        if not self.truth.offsets_file and self.truth.offsets_format == "auto":
            del out["truth"]["offsets_file"], out["truth"]["offsets_format"]
        out["truth"]["drift_arcsec"] = {p: list(c) for p, c in self.truth.drift_arcsec}
        if not self.truth.drift_arcsec:  # files of linear-drift simulations stay as they were
            del out["truth"]["drift_arcsec"]
        if self.drift.is_default:
            del out["drift"]
        if self.priors.drift_sd_arcsec == PriorsConfig.drift_sd_arcsec:
            del out["priors"]["drift_sd_arcsec"]
        for name, keys in _QUIET_DEFAULTS.items():  # files of earlier runs stay as they were
            if name == "scanning" and self.scanning.law != "rings":
                continue  # a continuous scan's file states every one of its values
            default = _SECTIONS[name]()
            for k in keys:
                if out[name][k] == _plain(getattr(default, k)):
                    del out[name][k]
        if self.beams.is_default:
            del out["beams"]  # files of beam-free simulations stay as they were
        else:
            for name in _CHANNEL_TABLES:
                out["beams"][name] = {(str(c) if c else "all"): v
                                      for c, v in getattr(self.beams, name)}
        return out

    def override(self, **changes) -> "Config":
        """A copy with ``section__key=value`` (or ``seed=``) changes, validated.

        ``None`` values are ignored, so command-line options that were
        not given can be passed straight through.
        """
        data = self.to_dict()
        for key, value in changes.items():
            if value is None:
                continue
            if key == "seed":
                data["seed"] = value
                continue
            section, _, name = key.partition("__")
            data.setdefault(section, {})[name] = value
        return Config.from_dict(data, source="override")

    def validate(self, *, source: str = "configuration") -> None:
        """Check every value against its section's constraints
        (:mod:`planck_bayes.config.constraints`), then the sections against
        each other; raise InputError naming the field."""
        m = self.mission
        if not 0 <= self.seed < 2**63:
            raise InputError(f"{source}: seed", self.seed,
                             "must be a non-negative integer below 2**63 (it is stored as a 64-bit "
                             "integer in the chains and records)")
        for name in _SECTIONS:
            check_section(getattr(self, name), f"{source}: {name}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", erfa.ErfaWarning)  # "dubious year" far from now
            start = _parse_date(f"{source}: mission.start", m.start)
            end = start + m.n_rings * m.ring_hours * u.hour
            first, last = Time(DE421_START, scale="tdb"), Time(DE421_END, scale="tdb")
            if start.tdb.jd < first.jd or end.tdb.jd > last.jd:
                side = (f"starts before its first day, {DE421_START}" if start.tdb.jd < first.jd
                        else f"ends after its last day, {DE421_END} 00:00 TDB")
                raise InputError(
                    f"{source}: mission.start", m.start,
                    f"the mission ({start.iso[:16]} .. {end.iso[:16]}, {m.n_rings} rings of "
                    f"{m.ring_hours:g} h) {side}: it must lie within the DE421 ephemeris, "
                    f"{DE421_START} .. {DE421_END}",
                )
        for w in self.priors.hyper_widths:
            value = getattr(self.noise, f"{w}_arcsec")
            if not value > 0:
                raise InputError(f"{source}: noise.{w}_arcsec", value,
                                 "must be positive when its width is a hyperparameter "
                                 "(priors.hyper_widths)")
        _validate_drift(self, source)
        v = self.validation
        if v.emcee_burn < 0 or v.emcee_steps <= v.emcee_burn:
            raise InputError(f"{source}: validation.emcee_steps", v.emcee_steps,
                             f"must exceed validation.emcee_burn = {v.emcee_burn} (>= 0)")
        o = self.orbit
        if o.kind in ("table", "spk") and not o.file:
            raise InputError(f"{source}: orbit.file", o.file, f'orbit.kind = "{o.kind}" needs a file')
        if self.focal_plane.file and m.focal_plane:
            raise InputError(f"{source}: focal_plane.file", self.focal_plane.file,
                             "give the focal plane once: mission.focal_plane is also set")
        _validate_scan(self, source)
        _validate_preset(self, source)
        _validate_beam_tables(self.beams, source)

    def brightness_table(self) -> dict:
        """Table 1 with this configuration's replacements, ``{planet: {GHz: K}}``."""
        from planck_bayes.model.photometry import BRIGHTNESS_TEMPERATURE_K

        table = {p: dict(row) for p, row in BRIGHTNESS_TEMPERATURE_K.items()}
        for p in PLANETS:
            table[p].update(dict(getattr(self.brightness, p)))
        return table

    @property
    def start_time(self) -> Time:
        """Start of ring 0, UTC."""
        return _parse_date("mission.start", self.mission.start)

    @property
    def drift_span_days(self) -> float | None:
        """The mission's length for the ``[drift]`` breakpoints, jumps and
        knots [days of TT from ``mission.start``]: with an attitude table,
        to its last pointing period's end (its gaps included); None when
        the rings are regular (``n_rings ring_hours / 24``) or the drift
        has no such days (the table is then not read)."""
        d = self.drift
        if not self.attitude.file or not (d.breakpoints_days or d.jumps_days or d.knots_days):
            return None
        return _attitude_span_days(self.attitude.file, self.attitude.time_scale,
                                   str(self.mission.start))


@functools.lru_cache(maxsize=8)
def _attitude_span_days(file: str, time_scale: str, start: str) -> float:
    """Days of TT from ``start`` to the attitude table's last end."""
    from planck_bayes.mission.attitude import read_attitude
    from planck_bayes.mission.rings import mission_days

    table = read_attitude(file, time_scale=time_scale)
    return float(mission_days(table.end_jd_tdb[-1:], _parse_date("mission.start", start))[0])


def _validate_drift(config: "Config", source: str) -> None:
    """[drift] against the mission, and [truth] drift_arcsec against [drift]."""
    from planck_bayes.model.drift import CALIBRATION, DriftModel, check_drift

    m = config.mission
    span = config.drift_span_days
    check_drift(config.drift, m.n_rings * m.ring_hours / 24.0 if span is None else span,
                ring_days=m.ring_hours / 24.0, source=source)
    n_extra = DriftModel.from_config(config.drift, m, mission_days=span).n_extra
    for name, coef in config.truth.drift_arcsec:
        if name not in CALIBRATION:
            raise InputError(f"{source}: truth.drift_arcsec.{name}", list(coef),
                             f"unknown calibration parameter; known: {', '.join(CALIBRATION)}")
        if len(coef) != n_extra:
            raise InputError(f"{source}: truth.drift_arcsec.{name}", list(coef),
                             f"must have {n_extra} coefficients, those of the [drift] model "
                             f"{config.drift.model!r}")


def _validate_scan(config: "Config", source: str) -> None:
    """A continuous scan (``[scanning] law = "spinning"``) against the rest:
    one spin rate, and no attitude table (whose pointing periods are rings)."""
    s = config.scanning
    if s.law != "spinning":
        return
    if config.noise.spin_rpm != s.spin_rpm:
        raise InputError(f"{source}: noise.spin_rpm", config.noise.spin_rpm,
                         f"must equal scanning.spin_rpm = {s.spin_rpm:g} rpm with scanning.law = "
                         '"spinning" (one spin rate for the scan and its noise)')
    if config.attitude.file:
        raise InputError(f"{source}: attitude.file", config.attitude.file,
                         'an attitude table is a ring scan: not with scanning.law = "spinning"')
    ring_only = NoiseConfig()
    for key in ("nutation_arcsec", "gain_drift_percent", "planet_at_crossing"):
        value = getattr(config.noise, key)
        if value != getattr(ring_only, key) and not (key == "nutation_arcsec" and value == 0):
            raise InputError(f"{source}: noise.{key}", value,
                             'a ring-scan option, not read with scanning.law = "spinning" '
                             "(docs/crossings.md: the crossing model's noise)")
    if not config.beams.is_default:
        raise InputError(f"{source}: beams", "set", 'the true beams are circular with '
                         'scanning.law = "spinning" (docs/crossings.md); [beams] is not read')
    if config.priors.beams != type(config.priors.beams)():
        raise InputError(f"{source}: priors.beams", "set", 'not read with scanning.law = '
                         '"spinning": the commands\' crossing posterior has the table\'s beams')


def _validate_preset(config: "Config", source: str) -> None:
    """``[focal_plane] preset``: no file beside it, and the boresight angle
    its telescopes are built for."""
    from planck_bayes.mission.litebird_focalplane import BORESIGHT_DEG

    fp = config.focal_plane
    if not fp.preset:
        return
    if fp.file or config.mission.focal_plane:
        raise InputError(f"{source}: focal_plane.preset", fp.preset,
                         "give the focal plane once: a focal-plane file is also set")
    if config.mission.boresight_deg != BORESIGHT_DEG:
        raise InputError(f"{source}: mission.boresight_deg", config.mission.boresight_deg,
                         f"must be {BORESIGHT_DEG:g} deg with focal_plane.preset = "
                         f"{fp.preset!r} (its telescopes' angle from the spin axis)")


def _validate_beam_tables(b: BeamsConfig, source: str) -> None:
    """[beams]' per-channel tables: channels one by one, values in range."""
    for c, e in b.ellipticity:
        if c == 0:
            raise InputError(f"{source}: beams.ellipticity", "all", "give the channels one by one")
        if not e >= 1.0:
            raise InputError(f"{source}: beams.ellipticity.{c}", e, "must be >= 1 (max FWHM / min FWHM)")
    for c, tau in b.tau_bol_s:
        if c == 0:
            raise InputError(f"{source}: beams.tau_bol_s", "all", "give the channels one by one")
        if not tau >= 0.0:
            raise InputError(f"{source}: beams.tau_bol_s.{c}", tau, "must be >= 0 (seconds)")
    for c, a in b.saturation_k:
        if not a > 0.0:
            raise InputError(f"{source}: beams.saturation_k.{c or 'all'}", a, "must be positive [K]")


def _resolve_inputs(data: dict, base: Path, source: str) -> dict:
    """Make ``attitude.file`` and ``orbit.file`` relative to the TOML's
    directory; with an attitude table, default ``mission.n_rings`` and
    ``mission.start`` from it."""
    for name in ("attitude", "orbit"):
        section = data.get(name)
        if isinstance(section, dict) and isinstance(section.get("file"), str) and section["file"]:
            section["file"] = str((base / section["file"]).resolve())
    att = data.get("attitude")
    if isinstance(att, dict) and isinstance(att.get("file"), str) and att["file"]:
        from planck_bayes.mission.attitude import read_attitude

        scale = att.get("time_scale", "utc")
        if not isinstance(scale, str):
            raise InputError(f"{source}: attitude.time_scale", scale, "must be a string")
        table = read_attitude(att["file"], time_scale=scale)
        mission = data.setdefault("mission", {})
        if isinstance(mission, dict):
            mission.setdefault("n_rings", len(table))
            mission.setdefault("start", table.start_time.utc.isot)
    return data


def _parse_date(field_name, value) -> Time:
    try:
        return Time(str(value), scale="utc")
    except Exception:
        raise InputError(field_name, value, "not a date (use ISO, e.g. 2008-07-01)") from None


def _coerce(field_name, value, default):
    """Coerce ``value`` to the type of ``default``, or raise InputError."""
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        raise InputError(field_name, value, "must be true or false")
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
            raise InputError(field_name, value, "must be an integer")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(field_name, value, "must be a number")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise InputError(field_name, value, "must be finite")
        return value
    if ": beams." in field_name and field_name.rsplit(".", 1)[1] in _CHANNEL_TABLES:
        return _coerce_channel_table(field_name, value)
    if field_name.endswith("truth.offsets"):
        return _coerce_offsets(field_name, value)
    if field_name.endswith("truth.drift_arcsec"):
        return _coerce_drift(field_name, value)
    if field_name.endswith(("breakpoints_days", "jumps_days", "knots_days")):
        if isinstance(value, str) or not isinstance(value, (list, tuple)):
            raise InputError(field_name, value, "must be a list of days")
        return tuple(_coerce(field_name, v, 0.0) for v in value)
    if ": brightness." in field_name or field_name.startswith("brightness."):
        return _coerce_brightness(field_name, value)
    if isinstance(default, tuple):
        if isinstance(value, str) or not isinstance(value, (list, tuple)):
            raise InputError(field_name, value, "must be a list")
        return tuple(str(v).lower() for v in value)
    if field_name.endswith(("detectors", "channels")):
        if value == "all":
            return "all"
        if isinstance(value, (list, tuple)) and value:
            if field_name.endswith("channels"):
                return tuple(_coerce(field_name, v, 0) for v in value)
            return tuple(str(v) for v in value)
        raise InputError(field_name, value, "must be \"all\" or a non-empty list")
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(field_name, value, "must be a string")
        return value
    return value


def _coerce_offsets(field_name, value):
    """``{name: [dx, dy]}`` or a sequence of ``(name, dx, dy)`` -> tuple."""
    if isinstance(value, dict):
        items = [(k, *v) if isinstance(v, (list, tuple)) else (k, v) for k, v in value.items()]
    elif isinstance(value, (list, tuple)):
        items = [tuple(v) if isinstance(v, (list, tuple)) else (v,) for v in value]
    else:
        raise InputError(field_name, value, 'must be a table {"detector" = [dx_arcsec, dy_arcsec]}')
    out = []
    for item in items:
        if len(item) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                     for v in item[1:]):
            raise InputError(f"{field_name}.{item[0]}", list(item[1:]), "must be [dx_arcsec, dy_arcsec]")
        out.append((str(item[0]), float(item[1]), float(item[2])))
    return tuple(out)


def _coerce_drift(field_name, value):
    """``{parameter: [c2, ...]}`` -> tuple of (parameter, tuple of float)."""
    if not isinstance(value, dict):
        raise InputError(field_name, value, "must be a table {psi_ref = [c2_arcsec, ...], ...}")
    out = []
    for name, coef in value.items():
        if isinstance(coef, str) or not isinstance(coef, (list, tuple)):
            raise InputError(f"{field_name}.{name}", coef, "must be a list of numbers [arcsec]")
        out.append((str(name), tuple(_coerce(f"{field_name}.{name}", c, 0.0) for c in coef)))
    return tuple(out)


_CHANNEL_TABLES = ("ellipticity", "tau_bol_s", "saturation_k")
_KNOWN_CHANNELS = (30, 44, 70, 100, 143, 217, 353, 545, 857)


def _coerce_channel_table(field_name, value):
    """``{channel: number}`` (channel ``"all"`` -> 0) or one number (all
    channels) -> sorted tuple of (int channel, float)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = {"all": value}
    if not isinstance(value, dict):
        raise InputError(field_name, value, 'must be a table {"857" = value, ...} by channel [GHz]')
    out = []
    for key, v in value.items():
        c = 0 if str(key) == "all" else None
        if c is None:
            try:
                c = int(key)
            except (TypeError, ValueError):
                raise InputError(f"{field_name}.{key}", v, f"unknown channel; known: {_KNOWN_CHANNELS}") from None
            if c not in _KNOWN_CHANNELS:
                raise InputError(f"{field_name}.{key}", v, f"unknown channel; known: {_KNOWN_CHANNELS}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v:
            raise InputError(f"{field_name}.{key}", v, "must be a number")
        out.append((c, float(v)))
    return tuple(sorted(out))


def _coerce_brightness(field_name, value):
    """``{channel: K}`` (or pairs) -> sorted tuple of (int channel, float K)."""
    items = value.items() if isinstance(value, dict) else value
    try:
        pairs = [(int(c), t) for c, t in items]
    except (TypeError, ValueError):
        raise InputError(field_name, value, 'must be a table {"217" = 172.0, ...} of K by GHz') from None
    known = (30, 44, 70, 100, 143, 217, 353, 545, 857)
    out = []
    for c, t in pairs:
        if c not in known:
            raise InputError(f"{field_name}.{c}", t, f"unknown channel; known: {known}")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not t > 0:
            raise InputError(f"{field_name}.{c}", t, "must be a positive temperature [K]")
        out.append((c, float(t)))
    return tuple(sorted(out))


def _build_section(klass, section: dict, where: str):
    defaults = {f.name: f.default for f in dataclasses.fields(klass)}
    unknown = set(section) - set(defaults)
    if unknown:
        key = sorted(unknown)[0]
        raise InputError(f"{where}.{key}", section[key], f"unknown key; known: {', '.join(defaults)}")
    values = {}
    for k, v in section.items():
        if dataclasses.is_dataclass(defaults[k]):  # a nested section, e.g. [priors.beams]
            if not isinstance(v, dict):
                raise InputError(f"{where}.{k}", v, "must be a table")
            values[k] = _build_section(type(defaults[k]), v, f"{where}.{k}")
        else:
            values[k] = _coerce(f"{where}.{k}", v, defaults[k])
    return klass(**values)


def load_config(path=None) -> Config:
    """Read a TOML configuration; ``None`` gives the built-in default.

    Raises
    ------
    InputError
        Unreadable or malformed file, or a bad value (naming the field).
    """
    if path is None:
        return Config()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark dropped
    except OSError as exc:
        raise InputError("config", str(path), f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        line = exc.object[: exc.start].count(b"\n") + 1
        raise InputError("config", str(path), f"not UTF-8 text (byte {exc.object[exc.start]:#04x} "
                         f"on line {line}); TOML files are UTF-8") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError("config", str(path), f"malformed TOML: {exc}") from None
    data = _resolve_inputs(data, path.parent, str(path))
    config = Config.from_dict(data, source=str(path))
    return _relative_to(config, path.parent)


def _relative_to(config: Config, base: Path) -> Config:
    """``[focal_plane] file`` and ``[truth] offsets_file`` taken relative to ``base``."""
    fp, t = config.focal_plane, config.truth
    if fp.file and not Path(fp.file).is_absolute():
        config = dataclasses.replace(config, focal_plane=dataclasses.replace(
            fp, file=str((base / fp.file).resolve())))
    if t.offsets_file and not Path(t.offsets_file).is_absolute():
        config = dataclasses.replace(config, truth=dataclasses.replace(
            t, offsets_file=str((base / t.offsets_file).resolve())))
    return config
