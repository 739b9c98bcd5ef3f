"""Probabilistic Movement Primitives for the robot's response trajectories.

A ProMP is a Gaussian over RBF weights: 7 dims (6 joints in rad + gripper
0..850) x ``n_basis`` normalised Gaussian RBFs on phase ``z`` in [0, 1]. The fit
is closed form (ridge least squares per demo, then mean and covariance over
demos) on each demo's own normalised phase: no padding to the longest demo,
which would squash short demos towards the start (FIELD-NOTES sections 1, 6).

Weights are laid out dim-major: ``w[d * n_basis + b]`` is basis ``b`` of dim
``d``, so the design matrix at one phase is ``kron(I_dims, basis(z))``.
File format: see ``docs/promp.md``.
"""

from __future__ import annotations

import json
import math
import struct
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
import numpy.typing as npt

from hrc import __version__
from hrc.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

DEFAULT_NAMES: tuple[str, ...] = ("j1", "j2", "j3", "j4", "j5", "j6", "gripper")
DT = 0.004  # the servo loop's 250 Hz period
FORMAT_NAME = "hrc.promp"
FORMAT_VERSION = 1
MAX_ROWS = 250 * 3600  # an hour at 250 Hz: a corrupt duration must not allocate gigabytes
PSD_TOL = 1e-9  # relative to the largest eigenvalue: gripper variances are ~1e5
ARRAYS = ("mean_w", "cov_w", "meta")
# what zipfile, zlib and numpy raise on a damaged archive or .npy header
_READ_ERRORS = (
    OSError,
    ValueError,
    EOFError,
    KeyError,
    NotImplementedError,
    RecursionError,
    struct.error,
    zipfile.BadZipFile,
    zlib.error,
)


def default_width(n_basis: int) -> float:
    """RBF standard deviation on phase: the centre spacing, so neighbours overlap."""
    return 1.0 / (n_basis - 1)


def _is_int(v: object) -> TypeGuard[int]:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: object) -> TypeGuard[float]:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _problem(
    *,
    dims: object,
    n_basis: object,
    names: object,
    width: object,
    margin: object,
    duration_s: object,
    mean_w: FloatArray,
    cov_w: FloatArray,
) -> tuple[str, str] | None:
    """(key, problem) for the first thing wrong with a ProMP's fields, else None."""
    if not _is_int(dims) or not 1 <= dims <= 64:
        return "dims", f"must be an integer in 1..64, got {dims!r}"
    if not _is_int(n_basis) or not 2 <= n_basis <= 256:
        return "n_basis", f"must be an integer in 2..256, got {n_basis!r}"
    if (
        not isinstance(names, tuple)
        or len(names) != dims
        or not all(isinstance(n, str) and n for n in names)
        or len(set(names)) != dims
    ):
        return "names", f"must be {dims} distinct non-empty strings, got {names!r}"
    if not _is_real(width) or width <= 0:
        return "width", f"must be a finite number > 0, got {width!r}"
    if not _is_real(margin) or not 0 <= margin <= 1:
        return "margin", f"must be a finite number in [0, 1], got {margin!r}"
    if not _is_real(duration_s) or duration_s <= 0:
        return "duration_s", f"must be a finite number > 0, got {duration_s!r}"
    k = dims * n_basis
    if mean_w.shape != (k,):
        return "mean_w", f"shape must be ({k},), got {mean_w.shape}"
    if not np.all(np.isfinite(mean_w)):
        return "mean_w", "must be finite"
    if cov_w.shape != (k, k):
        return "cov_w", f"shape must be ({k}, {k}), got {cov_w.shape}"
    if not np.all(np.isfinite(cov_w)):
        return "cov_w", "must be finite"
    scale = max(1.0, float(np.max(np.abs(cov_w))))
    if float(np.max(np.abs(cov_w - cov_w.T))) > 1e-9 * scale:
        return "cov_w", "must be symmetric"
    eig = np.linalg.eigvalsh(0.5 * (cov_w + cov_w.T))
    if float(eig[0]) < -PSD_TOL * max(1.0, float(eig[-1])):
        return "cov_w", f"must be positive semi-definite (smallest eigenvalue {eig[0]:.3g})"
    return None


def _frozen(a: object) -> FloatArray:
    out = np.array(a, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


def n_rows(duration_s: float, dt: float = DT) -> int:
    """Rows of a trajectory of ``duration_s`` at ``dt``: both endpoints included."""
    if not (_is_real(duration_s) and duration_s > 0):
        raise ConfigError(f"duration_s must be a finite number > 0, got {duration_s!r}")
    if not (_is_real(dt) and dt > 0):
        raise ConfigError(f"dt must be a finite number > 0, got {dt!r}")
    ratio = duration_s / dt
    if not ratio < MAX_ROWS:  # also catches an overflow to inf
        raise ConfigError(f"{duration_s} s at dt={dt} is more than {MAX_ROWS} rows")
    return round(ratio) + 1


@dataclass(frozen=True, eq=False)  # eq on arrays would be ambiguous
class ProMP:
    """A Gaussian over RBF weights; trajectories are sampled on phase [0, 1]."""

    mean_w: FloatArray
    cov_w: FloatArray
    duration_s: float  # mean demo duration: the default replay duration
    n_basis: int = 15
    width: float = 1.0 / 14  # RBF standard deviation on phase: default_width(15)
    margin: float = 0.0  # centres span [-margin, 1 + margin]
    dims: int = 7
    names: tuple[str, ...] = DEFAULT_NAMES

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean_w", _frozen(self.mean_w))
        object.__setattr__(self, "cov_w", _frozen(self.cov_w))
        object.__setattr__(self, "names", tuple(self.names))
        bad = _problem(
            dims=self.dims,
            n_basis=self.n_basis,
            names=self.names,
            width=self.width,
            margin=self.margin,
            duration_s=self.duration_s,
            mean_w=self.mean_w,
            cov_w=self.cov_w,
        )
        if bad is not None:
            raise ConfigError(bad[1], key=bad[0])

    @property
    def centres(self) -> FloatArray:
        return np.linspace(-self.margin, 1.0 + self.margin, self.n_basis)

    def basis(self, phase: npt.ArrayLike) -> FloatArray:
        """(T, n_basis) Gaussian RBFs at ``phase``, each row normalised to sum 1."""
        z = np.atleast_1d(np.asarray(phase, dtype=np.float64))
        if z.ndim != 1 or not np.all(np.isfinite(z)):
            raise ConfigError("phase must be a finite 1-D array")
        g = np.exp(-0.5 * ((z[:, None] - self.centres[None, :]) / self.width) ** 2)
        s = g.sum(axis=1, keepdims=True)
        # far outside [0, 1] every RBF underflows: fall back to the nearest centre
        nearest = np.argmin(np.abs(z[:, None] - self.centres[None, :]), axis=1)
        zero = s[:, 0] <= 0
        g[zero] = 0.0
        g[zero, nearest[zero]] = 1.0
        s[zero] = 1.0
        out: FloatArray = g / s
        return out

    def design(self, phase: float) -> FloatArray:
        """(dims, dims*n_basis) block-diagonal design matrix at one phase."""
        return np.asarray(np.kron(np.eye(self.dims), self.basis([phase])), dtype=np.float64)

    def _phase(self, duration_s: float | None, dt: float) -> FloatArray:
        # exactly N points with both endpoints: never arange with a float step
        n = n_rows(self.duration_s if duration_s is None else duration_s, dt)
        out: FloatArray = np.linspace(0.0, 1.0, n)
        return out

    def _trajectory(self, w: FloatArray, duration_s: float | None, dt: float) -> FloatArray:
        phi = self.basis(self._phase(duration_s, dt))
        out: FloatArray = phi @ w.reshape(self.dims, self.n_basis).T
        return out

    def mean_trajectory(self, duration_s: float | None = None, dt: float = DT) -> FloatArray:
        """(N, dims) mean, N = round(duration_s / dt) + 1; another duration rescales time."""
        return self._trajectory(self.mean_w, duration_s, dt)

    def std_trajectory(self, duration_s: float | None = None, dt: float = DT) -> FloatArray:
        """(N, dims) marginal standard deviation per time step and dim."""
        phi = self.basis(self._phase(duration_s, dt))
        d, b = self.dims, self.n_basis
        # the diagonal blocks suffice: var[t, d] = phi_t' C_dd phi_t
        blocks = self.cov_w.reshape(d, b, d, b)[np.arange(d), :, np.arange(d), :]
        var = (np.tensordot(phi, blocks, axes=(1, 1)) * phi[:, None, :]).sum(axis=2)
        out: FloatArray = np.sqrt(np.clip(var, 0.0, None))
        return out

    def sample(
        self, rng: np.random.Generator, duration_s: float | None = None, dt: float = DT
    ) -> FloatArray:
        """(N, dims) trajectory from one weight vector drawn from the distribution."""
        lam, vec = np.linalg.eigh(self.cov_w)  # eigh: the covariance may be singular
        z = rng.standard_normal(lam.shape[0])
        w = self.mean_w + vec @ (np.sqrt(np.clip(lam, 0.0, None)) * z)
        return self._trajectory(w, duration_s, dt)

    def condition(self, q: npt.ArrayLike, sigma: float = 1e-4, at_phase: float = 1.0) -> ProMP:
        """The distribution given that the trajectory passes through ``q`` at ``at_phase``.

        ``sigma`` is the observation variance (same units squared as ``q``). The mean
        reaches ``q`` only as far as the prior allows: where demos agreed, it barely moves.
        """
        y = np.asarray(q, dtype=np.float64)
        if y.shape != (self.dims,) or not np.all(np.isfinite(y)):
            raise ConfigError(f"waypoint must be {self.dims} finite values, got shape {y.shape}")
        if not (_is_real(sigma) and sigma > 0):
            raise ConfigError(f"sigma must be a finite number > 0, got {sigma!r}")
        if not (_is_real(at_phase) and 0.0 <= at_phase <= 1.0):
            raise ConfigError(f"at_phase must be in [0, 1], got {at_phase!r}")
        phi = self.design(at_phase)
        cov = self.cov_w
        s = sigma * np.eye(self.dims) + phi @ cov @ phi.T
        k = np.linalg.solve(s, phi @ cov).T  # S and cov are symmetric: K = cov phi' S^-1
        mean = self.mean_w + k @ (y - phi @ self.mean_w)
        # Joseph form: stays symmetric PSD where cov - K phi cov loses it to rounding
        a = np.eye(cov.shape[0]) - k @ phi
        new_cov = a @ cov @ a.T + sigma * (k @ k.T)
        new_cov = 0.5 * (new_cov + new_cov.T)
        return self._with(mean, new_cov)

    def condition_start(self, q_start: npt.ArrayLike, sigma: float = 1e-4) -> ProMP:
        """Condition on the current pose at phase 0."""
        return self.condition(q_start, sigma=sigma, at_phase=0.0)

    def _with(self, mean_w: FloatArray, cov_w: FloatArray) -> ProMP:
        return ProMP(
            mean_w=mean_w,
            cov_w=cov_w,
            duration_s=self.duration_s,
            n_basis=self.n_basis,
            width=self.width,
            margin=self.margin,
            dims=self.dims,
            names=self.names,
        )

    def save(self, path: str | Path, dt: float = DT) -> None:
        """Write the documented ``.npz`` format (docs/promp.md)."""
        meta = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "dims": self.dims,
            "names": list(self.names),
            "n_basis": self.n_basis,
            "width": self.width,
            "margin": self.margin,
            "duration_s": self.duration_s,
            "dt": dt,
            "created_by": f"hrc {__version__}",
        }
        with Path(path).open("wb") as f:
            np.savez(f, mean_w=self.mean_w, cov_w=self.cov_w, meta=np.array(json.dumps(meta)))


def _read_member(zf: zipfile.ZipFile, name: str) -> npt.NDArray[Any]:
    """One .npy member, its header checked before any allocation."""
    info = zf.getinfo(name + ".npy")
    with zf.open(info) as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    if dtype.hasobject:
        raise ValueError("object arrays are not allowed")
    if math.prod(shape) * dtype.itemsize > info.file_size:
        raise ValueError("header promises more data than the file holds")
    with zf.open(info) as f:
        arr: npt.NDArray[Any] = np.lib.format.read_array(f, allow_pickle=False)
    return arr


def load(path: str | Path) -> ProMP:
    """Read a ProMP saved by ``ProMP.save``; anything wrong raises ConfigError."""
    src = str(path)
    try:
        with zipfile.ZipFile(path) as zf:
            members = sorted(n.removesuffix(".npy") for n in zf.namelist())
            if members != sorted(ARRAYS):
                raise ConfigError(f"arrays must be {sorted(ARRAYS)}, got {members}", source=src)
            raw = {name: _read_member(zf, name) for name in ARRAYS}
    except ConfigError:
        raise
    except _READ_ERRORS as e:
        raise ConfigError(f"not a readable .npz file ({type(e).__name__}: {e})", source=src) from e
    m = raw["meta"]
    if m.shape != () or m.dtype.kind != "U":
        raise ConfigError("must be a 0-d unicode string", source=src, key="meta")
    try:
        meta = json.loads(str(m))
    except (ValueError, RecursionError) as e:
        raise ConfigError(f"not JSON ({e})", source=src, key="meta") from e
    if not isinstance(meta, dict):
        raise ConfigError("must be a JSON object", source=src, key="meta")
    if meta.get("format") != FORMAT_NAME or meta.get("version") != FORMAT_VERSION:
        raise ConfigError(
            f"format/version must be {FORMAT_NAME!r}/{FORMAT_VERSION}, "
            f"got {meta.get('format')!r}/{meta.get('version')!r}",
            source=src,
            key="meta",
        )
    dt = meta.get("dt")
    if not (_is_real(dt) and dt > 0):
        raise ConfigError(f"must be a finite number > 0, got {dt!r}", source=src, key="meta.dt")
    if not isinstance(meta.get("created_by"), str):
        raise ConfigError("must be a string", source=src, key="meta.created_by")
    names = meta.get("names")
    names = tuple(names) if isinstance(names, list) else names
    arrays: dict[str, FloatArray] = {}
    for key in ("mean_w", "cov_w"):
        a = raw[key]
        if a.dtype != np.float64:
            raise ConfigError(f"dtype must be float64, got {a.dtype}", source=src, key=key)
        arrays[key] = a
    bad = _problem(
        dims=meta.get("dims"),
        n_basis=meta.get("n_basis"),
        names=names,
        width=meta.get("width"),
        margin=meta.get("margin"),
        duration_s=meta.get("duration_s"),
        mean_w=arrays["mean_w"],
        cov_w=arrays["cov_w"],
    )
    if bad is not None:
        key = bad[0] if bad[0] in ("mean_w", "cov_w") else f"meta.{bad[0]}"
        raise ConfigError(bad[1], source=src, key=key)
    return ProMP(
        mean_w=arrays["mean_w"],
        cov_w=arrays["cov_w"],
        duration_s=float(meta["duration_s"]),
        n_basis=int(meta["n_basis"]),
        width=float(meta["width"]),
        margin=float(meta["margin"]),
        dims=int(meta["dims"]),
        names=tuple(str(n) for n in meta["names"]),
    )


def fit_promp(
    demos: Sequence[npt.ArrayLike],
    dt: float = DT,
    n_basis: int = 15,
    ridge: float = 1e-6,
    *,
    width: float | None = None,
    margin: float = 0.0,
    cov_reg: float = 1e-9,
    names: Sequence[str] | None = None,
) -> ProMP:
    """Closed-form ProMP fit on each demo's own phase linspace(0, 1, T_i): no padding.

    Per demo, ridge least squares gives weights; their mean and covariance (ddof 1,
    plus ``cov_reg`` on the diagonal) give the distribution; duration = mean(T_i - 1) * dt.
    """
    if len(demos) == 0:
        raise ConfigError("need at least one demonstration")
    if not (_is_real(ridge) and ridge >= 0) or not (_is_real(cov_reg) and cov_reg >= 0):
        raise ConfigError("ridge and cov_reg must be finite numbers >= 0")
    arrs = [np.asarray(d, dtype=np.float64) for d in demos]
    dims = arrs[0].shape[1] if arrs[0].ndim == 2 else -1
    for i, a in enumerate(arrs):
        if a.ndim != 2 or a.shape[1] != dims or a.shape[0] < 2:
            raise ConfigError(f"demo {i}: must be (T >= 2, {dims}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ConfigError(f"demo {i}: must be finite")
    if names is None:
        if dims != len(DEFAULT_NAMES):
            raise ConfigError(f"{dims} dims: pass names")
        names = DEFAULT_NAMES
    # a throwaway model gives the basis; its distribution is replaced below
    k = dims * n_basis
    shape = ProMP(
        mean_w=np.zeros(k),
        cov_w=np.eye(k),
        duration_s=1.0,
        n_basis=n_basis,
        width=default_width(n_basis) if width is None else width,
        margin=margin,
        dims=dims,
        names=tuple(names),
    )
    reg = ridge * np.eye(n_basis)
    ws = np.empty((len(arrs), k))
    for i, a in enumerate(arrs):
        phi = shape.basis(np.linspace(0.0, 1.0, a.shape[0]))
        w = np.linalg.solve(phi.T @ phi + reg, phi.T @ a)  # (n_basis, dims)
        ws[i] = w.T.reshape(-1)
    mean = ws.mean(axis=0)
    cov = np.cov(ws, rowvar=False, ddof=1) if len(arrs) > 1 else np.zeros((k, k))
    cov = 0.5 * (cov + cov.T) + cov_reg * np.eye(k)
    # T samples span (T - 1) * dt: replaying one demo's fit gives back T rows
    duration = float(np.mean([a.shape[0] - 1 for a in arrs])) * dt
    return ProMP(
        mean_w=mean,
        cov_w=cov,
        duration_s=duration,
        n_basis=n_basis,
        width=shape.width,
        margin=margin,
        dims=dims,
        names=shape.names,
    )
