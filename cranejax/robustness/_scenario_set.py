"""A scenario set: the factor table of a study, savable and reloadable exactly.

``ScenarioSet`` holds one float64 (or bool) column per factor of
``FACTORS`` (N rows), the grid-cell index of each row and the per-scenario
noise seeds.  ``to_scenarios(idx)`` builds a batched ``cranejax.Scenario``
(radians and SI inside) for a group of rows that share the structural
choices (friction on/off, control period, noise on/off).

Files: ``save(path)`` writes NPZ (``.npz``, no pickles: numeric arrays plus
a JSON string) or JSON (``.json``, shortest round-trip floats, ``inf`` as the
string "inf": ``cranejax.common.jsonio``); ``ScenarioSet.load`` reads either
back bit for bit.
"""

from __future__ import annotations

import math
import os
import zipfile
from dataclasses import dataclass, field

import numpy as np

from ..common import jsonio
from ..common.config import ConfigError
from ..common.io import atomic_write_bytes
from ..common.units import RAD_PER_DEG
from ..sim.factors import ADDED_LATER, FACTORS, FRICTION_COEFFICIENTS, TABLE_II_RESOLUTION, factors_within, scaled_friction
from ..sim.timing import whole_multiple

FORMAT = "cranejax.robustness.ScenarioSet/1"


def resolution_vector(base: dict) -> np.ndarray:
    """Table II–style resolutions (theta_s_deg, x_mm, l_mm, swing_deg) → the
    per-coordinate step (θs rad, x m, l m, θ1 rad, θ2 rad), shape (5,)."""
    return np.array([base["theta_s_deg"] * RAD_PER_DEG, base["x_mm"] * 1e-3, base["l_mm"] * 1e-3,
                     base["swing_deg"] * RAD_PER_DEG, base["swing_deg"] * RAD_PER_DEG])




def _loop_dynamics(delay_periods, lag_s) -> dict:
    """The ``delay`` and ``actuator_lag`` arguments of a scenario (batch) from
    the factor columns: left out (None: the delay- and lag-free program)
    where no row has any."""
    out = {}
    if np.any(delay_periods > 0):
        out["delay"] = delay_periods.astype(np.int32)
    if np.any(lag_s > 0):
        out["actuator_lag"] = np.repeat(np.asarray(lag_s, float)[..., None], 3, axis=-1)
    return out


@dataclass(frozen=True)
class GroupKey:
    """What must be equal within one ``simulate`` call."""

    friction: bool
    control_period: float  # s; 0 = continuous
    noisy: bool

    def label(self) -> str:
        ts = "continuous" if self.control_period == 0 else f"Ts={self.control_period * 1e3:g}ms"
        return f"friction={'on' if self.friction else 'off'};{ts}"


@dataclass
class ScenarioSet:
    """N scenarios as a table of factor columns (see module docstring).

    columns: factor name → array (N,) (float64; ``friction`` bool).
    cell: (N,) int, grid-cell index of each row.
    noise_seed: (N,) int32, seed of each scenario's sensor noise.
    sensor_base: the resolutions that ``quantization`` and ``noise`` multiply
      (keys theta_s_deg, x_mm, l_mm, swing_deg; default the paper's Table II).
    meta: free-form JSON-ready description (study name, seed, distributions).
    """

    columns: dict
    cell: np.ndarray
    noise_seed: np.ndarray
    sensor_base: dict = field(default_factory=lambda: dict(TABLE_II_RESOLUTION))
    meta: dict = field(default_factory=dict)
    #: the nominal crane (a ``cranejax.plant.PlantDescription``: g, cable bounds, friction that
    #: ``friction_scale`` scales, actuator rate limits), or None for the paper's rig
    plant: object = None

    def __post_init__(self):
        # a set saved before a factor existed: the value it stood for (the paper's friction, no delay, no lag)
        older = {n: np.full(len(self.cell), v) for n, v in ADDED_LATER.items() if n not in self.columns}
        if older:
            self.columns = {**self.columns, **older}
        missing = [n for n in FACTORS if n not in self.columns]
        if missing:
            raise ValueError(f"scenario set lacks factor column(s) {missing}")
        unknown = sorted(set(self.columns) - set(FACTORS))
        if unknown:
            raise ValueError(f"scenario set has unknown column(s) {unknown}")
        n = len(self.cell)
        for name in FACTORS:
            dtype = bool if FACTORS[name].kind == "bool" else np.float64
            col = np.asarray(self.columns[name], dtype=dtype)
            if col.shape != (n,):
                raise ValueError(f"column {name} has shape {col.shape}, expected ({n},)")
            self.columns[name] = col
        self.cell = np.asarray(self.cell, dtype=np.int64)
        self.noise_seed = np.asarray(self.noise_seed, dtype=np.int32)
        self.sensor_base = {k: float(self.sensor_base[k]) for k in TABLE_II_RESOLUTION}

    def __len__(self) -> int:
        return len(self.cell)

    def __eq__(self, other) -> bool:
        if not isinstance(other, ScenarioSet) or len(self) != len(other):
            return False
        return (all(np.array_equal(self.columns[n], other.columns[n]) for n in FACTORS)
                and np.array_equal(self.cell, other.cell) and np.array_equal(self.noise_seed, other.noise_seed)
                and self.sensor_base == other.sensor_base)

    # ------------------------------------------------------------------ checks
    def validate(self, dt: float = 1e-3) -> None:
        """Raise ConfigError naming ``factors.<name>`` for a value out of range."""
        c = self.columns

        def bad(name, ok, what):
            if not np.all(ok):
                i = int(np.flatnonzero(~np.asarray(ok))[0])
                raise ConfigError(f"factors.{name}: {what}; got {c[name][i].item()!r} (scenario {i})")

        table = FACTORS if self.plant is None else factors_within(self.plant.params.l_min, self.plant.params.l_max)
        for name, f in table.items():  # the ranges the vocabulary declares (inf only where allowed)
            if f.kind != "bool":
                bad(name, f.contains(c[name]) & (np.isfinite(c[name]) | f.allow_inf), f"must lie {f.where} {f.range_text()}")
        ts = c["control_period"]
        periods, row = np.unique(ts, return_inverse=True)  # few distinct periods: check each once
        whole = np.array([t == 0 or (t > 0 and whole_multiple(float(t), dt) is not None) for t in periods], bool)
        bad("control_period", whole[row.reshape(ts.shape)],
            f"must be a whole multiple of simulation.dt = {dt} s (or 0 for continuous control)")
        bad("noise", (c["noise"] == 0) | (ts > 0), "sensor noise needs sampled control (control_period > 0)")
        bad("delay_periods", (c["delay_periods"] == 0) | (ts > 0), "a delay needs sampled control (control_period > 0)")
        lag = c["actuator_lag_s"]
        bad("actuator_lag_s", (lag == 0) | (ts > 0), "actuator lag needs sampled control (control_period > 0)")
        bad("actuator_lag_s", (lag == 0) | (lag >= dt), f"must be 0 (ideal actuators) or >= simulation.dt = {dt} s")

    # ----------------------------------------------------------------- groups
    def groups(self) -> dict:
        """GroupKey → sorted row indices, ordered by first appearance.

        Rows are grouped by friction on/off and control period (what changes
        the compiled rollout); a group carries a noise array (``noisy``) when
        any of its rows has noise > 0 — rows with noise 0 then add exactly
        0 · N(0, 1) to their measurements, i.e. nothing."""
        out = {}
        c = self.columns
        for i, (f, t) in enumerate(zip(c["friction"], c["control_period"])):
            out.setdefault((bool(f), float(t)), []).append(i)
        return {GroupKey(f, t, bool(np.any(c["noise"][v] > 0))): np.asarray(v, dtype=np.int64)
                for (f, t), v in out.items()}

    def row(self, i: int) -> dict:
        """Factor values of scenario ``i`` (plus its noise seed), plain Python."""
        d = {n: (bool(self.columns[n][i]) if FACTORS[n].kind == "bool" else float(self.columns[n][i]))
             for n in FACTORS}
        d["seed"] = int(self.noise_seed[i])
        return d

    # -------------------------------------------------------------- scenarios
    def to_scenarios(self, idx, noisy: bool | None = None):
        """A batched ``cranejax.Scenario`` for rows ``idx`` (1-D int array).

        All rows must share ``friction``; ``noisy`` forces whether the batch
        carries a noise array (default: whether any row has noise > 0).
        Built and validated by ``cranejax.scenarios_from_arrays``; leaves
        are float64 NumPy arrays; ``simulate`` casts them.
        """
        import cranejax as cj

        idx = np.asarray(idx, dtype=np.int64)
        c = {n: v[idx] for n, v in self.columns.items()}
        fr = np.unique(c["friction"])
        if len(fr) != 1:
            raise ValueError("to_scenarios needs rows that share friction on/off (use groups())")
        plant = self._params(c, bool(fr[0]))
        start = np.stack([c["start_theta_s_deg"] * RAD_PER_DEG, c["start_x"], c["start_l"],
                          c["start_theta1_deg"] * RAD_PER_DEG, c["start_theta2_deg"] * RAD_PER_DEG], axis=-1)
        target = np.stack([c["target_theta_s_deg"] * RAD_PER_DEG, c["target_x"], c["target_l"]], axis=-1)
        speed = c["kick_speed_deg_s"] * RAD_PER_DEG
        direction = c["kick_direction_deg"] * RAD_PER_DEG
        zeros = np.zeros(len(idx))
        kick_dq = np.stack([zeros, zeros, zeros, speed * np.cos(direction), speed * np.sin(direction)], axis=-1)
        res = resolution_vector(self.sensor_base)
        noisy = bool(np.any(c["noise"] > 0)) if noisy is None else noisy
        return cj.scenarios_from_arrays(
            plant=plant, start=start, target=target, kick_time=c["kick_time"], kick_dq=kick_dq,
            u_max=np.stack([c["u_max_tau_s"], c["u_max_F_x"], c["u_max_F_l"]], axis=-1),
            sensor_resolution=c["quantization"][:, None] * res[None, :],
            sensor_noise_std=(c["noise"][:, None] * self._noise_base()[None, :]) if noisy else None,
            seed=self.noise_seed[idx], batch=len(idx), **self._loop_dynamics(c["delay_periods"], c["actuator_lag_s"]),
        )

    def _params(self, c, friction: bool):
        """The true ``CraneParams`` of rows ``c`` (factor name → column, or one
        row's values): masses and inertia from the columns, g and the cable
        bounds from the nominal crane, its friction (the paper's without a
        plant) × ``friction_scale`` and the per-axis ``AXIS_fK_scale`` where
        friction is on."""
        import cranejax as cj

        base = cj.CraneParams() if self.plant is None else self.plant.params
        if friction and base.friction is None and self.plant is not None:
            raise ConfigError("factors.friction: true, but the plant file has no [friction] table to scale")
        fr = (scaled_friction(c["friction_scale"], None if self.plant is None else base.friction,
                              {n: c[n] for n in FRICTION_COEFFICIENTS}) if friction else None)
        return cj.CraneParams(m_c=c["m_c"], m_t=c["m_t"], J=c["J"], g=base.g, l_min=base.l_min, l_max=base.l_max,
                              friction=fr)

    def _noise_base(self) -> np.ndarray:
        """What ``noise`` multiplies, (5,): the nominal crane's noise σ when it
        has one, else the sensor resolutions (``sensor_base``)."""
        if self.plant is not None and self.plant.sensor_noise_std is not None:
            return np.asarray(self.plant.sensor_noise_std, float)
        return resolution_vector(self.sensor_base)

    def _loop_dynamics(self, delay_periods, lag_s) -> dict:
        """``_loop_dynamics`` of the columns; with a nominal crane, a row whose
        ``actuator_lag_s`` is 0 has the crane's own per-axis lags, and its
        rate limits apply on the lagged axes."""
        out = _loop_dynamics(delay_periods, lag_s)
        if self.plant is None or not self.plant.has_actuator_dynamics:
            return out
        own = np.asarray(self.plant.actuator_lag, float)
        lag = np.where(np.asarray(lag_s)[..., None] > 0, np.asarray(lag_s, float)[..., None], own)
        if np.any(lag > 0):
            out["actuator_lag"] = lag
            out["rate_limit"] = np.where(lag > 0, np.asarray(self.plant.rate_limit, float), np.inf)
        return out

    def scenario(self, i: int):
        """Scenario ``i`` alone, built (and validated) by ``cranejax.scenario``:
        the same numbers a single run would use.  Returns (Scenario,
        control_period s, 0 meaning continuous)."""
        import cranejax as cj

        r = self.row(i)
        res = resolution_vector(self.sensor_base)
        sp, dr = r["kick_speed_deg_s"] * RAD_PER_DEG, r["kick_direction_deg"] * RAD_PER_DEG
        sc = cj.scenario(
            plant=self._params(r, r["friction"]),
            start=(r["start_theta_s_deg"] * RAD_PER_DEG, r["start_x"], r["start_l"], r["start_theta1_deg"] * RAD_PER_DEG,
                   r["start_theta2_deg"] * RAD_PER_DEG),
            target=(r["target_theta_s_deg"] * RAD_PER_DEG, r["target_x"], r["target_l"]),
            kick_time=r["kick_time"], kick_dq=(0.0, 0.0, 0.0, sp * math.cos(dr), sp * math.sin(dr)),
            u_max=(r["u_max_tau_s"], r["u_max_F_x"], r["u_max_F_l"]),
            sensor_resolution=tuple(r["quantization"] * res),
            sensor_noise_std=tuple(r["noise"] * self._noise_base()) if r["noise"] > 0 else None,
            seed=r["seed"], **self._loop_dynamics(np.asarray(r["delay_periods"]), np.asarray(r["actuator_lag_s"])),
        )
        return sc, r["control_period"]

    # -------------------------------------------------------------------- I/O
    def save(self, path) -> None:
        """Write the set to ``path`` (.npz or .json), atomically."""
        path = os.fspath(path)
        header = {"format": FORMAT, "sensor_base": self.sensor_base, "meta": self.meta}
        if path.endswith(".json"):
            body = dict(header, n=len(self), cell=self.cell.tolist(), noise_seed=self.noise_seed.tolist(),
                        columns={n: self.columns[n] for n in FACTORS})
            jsonio.write(path, body, indent=1)
        elif path.endswith(".npz"):
            import io

            buf = io.BytesIO()
            arrays = {f"factor__{n}": self.columns[n] for n in FACTORS}
            np.savez(buf, header=np.array(jsonio.dumps(header)), cell=self.cell, noise_seed=self.noise_seed, **arrays)
            atomic_write_bytes(path, buf.getvalue())
        else:
            raise ValueError(f"scenario set file must end in .npz or .json, got {path!r}")

    @classmethod
    def load(cls, path) -> "ScenarioSet":
        """Read a set written by ``save`` (.npz without pickles, or .json).
        Raises OSError (cannot read) or ValueError (not a scenario set)."""
        path = os.fspath(path)
        try:
            return cls._read(path)
        except (KeyError, TypeError, AttributeError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not a cranejax scenario set ({type(exc).__name__}: {exc})") from None

    @classmethod
    def _read(cls, path) -> "ScenarioSet":
        if path.endswith(".json"):
            body = jsonio.load(path)
            if not isinstance(body, dict) or body.get("format") != FORMAT:
                raise ValueError(f"{path}: not a cranejax scenario set (no format {FORMAT!r})")
            cols = {n: np.asarray(vals) for n, vals in body["columns"].items()}
            return cls(cols, np.asarray(body["cell"]), np.asarray(body["noise_seed"]), body["sensor_base"],
                       body.get("meta", {}))
        if path.endswith(".npz"):
            with np.load(path, allow_pickle=False) as z:
                header = jsonio.loads(str(z["header"]))
                if header.get("format") != FORMAT:
                    raise ValueError(f"{path}: not a cranejax scenario set (format {header.get('format')!r})")
                cols = {k[len("factor__"):]: z[k] for k in z.files if k.startswith("factor__")}
                return cls(cols, z["cell"], z["noise_seed"], header["sensor_base"], header.get("meta", {}))
        raise ValueError(f"scenario set file must end in .npz or .json, got {path!r}")

    def write_csv(self, path) -> None:
        """Human-readable table: one row per scenario, factor values and seed."""
        import csv
        import io

        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["scenario", "cell", *FACTORS, "seed"])
        for i in range(len(self)):
            r = self.row(i)
            w.writerow([i, int(self.cell[i])] + [_fmt(r[n]) for n in FACTORS] + [r["seed"]])
        atomic_write_bytes(path, buf.getvalue().encode())


def _fmt(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v))
