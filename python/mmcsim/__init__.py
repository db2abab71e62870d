"""mmcsim: batch modal integration for spacecraft pointing jitter, from Python.

numpy in, numpy out. A thin layer over the Rust library (the same code the ``mmcsim``
command line runs, so the same inputs give the same bits):

* :class:`Model` -- modal models: :meth:`Model.load`, :meth:`Model.from_arrays`,
  :meth:`Model.import_nastran`, :meth:`Model.export`.
* :func:`simulate` -- open-loop response of a model to sampled inputs, for one case or a
  batch (each case its own inputs, frequencies and damping).
* :func:`jitter` -- sliding-window peak-to-peak and RMS jitter, vectorised over leading axes.
* :func:`run_scenario` -- one MMC study case (``mmcsim run``): histories and jitter table.
* :func:`study` -- sweeps and Monte Carlo studies (``mmcsim study``): the per-case table.
* :func:`gpu_info` -- the GPU adapters (``mmcsim gpu info``).

Every error is an :class:`MmcError` carrying the command line's one-line message, with a
``field`` attribute naming the file and field (or the argument) that is wrong. Long calls
release the GIL, report progress to an optional callback and stop on Ctrl-C
(``KeyboardInterrupt``).
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any, Callable, Dict, Mapping, NamedTuple, Optional, Sequence, Union

import numpy as np

from . import _native
from ._native import ARCSEC_PER_RAD, MmcError, Model

__version__: str = _native.__version__

__all__ = [
    "ARCSEC_PER_RAD",
    "DEFAULT_WINDOWS_S",
    "MmcError",
    "Model",
    "Simulation",
    "ScenarioResult",
    "gpu_info",
    "jitter",
    "run_scenario",
    "simulate",
    "study",
]

#: The default jitter windows of the command line, s.
DEFAULT_WINDOWS_S = (1.0, 9.0, 60.0, 1000.0)

PathLike = Union[str, "os.PathLike[str]"]
#: A progress callback ``callback(done, total, unit)``, ``True`` for a tqdm bar (or a line on
#: stderr without tqdm), or a tqdm-like object with ``total``, ``n`` and ``refresh()``.
ProgressArg = Union[None, bool, Callable[[int, int, str], Any], Any]


class Simulation(NamedTuple):
    """The result of :func:`simulate` (unpacks as ``t, y``).

    Attributes
    ----------
    t : numpy.ndarray
        Output sample times ``[steps + 1]``, s: ``t[0] + k * dt``.
    y : numpy.ndarray
        Outputs, ``[steps + 1, outputs]`` or ``[cases, steps + 1, outputs]`` when the call
        was batched (``u`` 3-D or per-case ``omega``/``zeta``); ``y[..., 0, :]`` is 0 (rest).
    """

    t: np.ndarray
    y: np.ndarray


class ScenarioResult(NamedTuple):
    """The result of :func:`run_scenario`.

    Attributes
    ----------
    jitter : dict
        ``jitter.json`` of ``mmcsim run`` as a dict: per axis the uncompensated and
        compensated jitter (arcsec) for every window.
    table : str
        ``jitter.txt``: the jitter table in the report's layout.
    histories : dict
        ``{"uncompensated": {...}, "compensated": {...}}`` (the second only when the scenario
        compensates): each maps ``"t"`` and every channel name to a 1-D array and
        ``"units"`` to ``{channel: unit}``.
    """

    jitter: Dict[str, Any]
    table: str
    histories: Dict[str, Dict[str, Any]]


def _progress(progress: ProgressArg) -> Optional[Callable[[int, int, str], Any]]:
    """The native callback ``(done, total, unit)`` for a :data:`ProgressArg`."""
    if progress is None or progress is False:
        return None
    if progress is True:
        try:
            from tqdm.auto import tqdm
        except ImportError:
            return _StderrProgress()
        return _TqdmProgress(tqdm(total=0))
    if hasattr(progress, "refresh") and hasattr(progress, "n"):
        return _TqdmProgress(progress)
    if callable(progress):
        return progress
    raise TypeError(
        "progress must be None, True, a callable (done, total, unit) or a tqdm-like bar"
    )


class _TqdmProgress:
    """Drives a tqdm-like bar from ``(done, total, unit)`` reports."""

    def __init__(self, bar: Any) -> None:
        self.bar = bar

    def __call__(self, done: int, total: int, unit: str) -> None:
        if self.bar.total != total:
            self.bar.total = total
            self.bar.unit = unit
        self.bar.n = done
        self.bar.refresh()
        if done >= total and hasattr(self.bar, "close"):
            self.bar.close()


class _StderrProgress:
    """A percentage on stderr, for ``progress=True`` without tqdm."""

    def __call__(self, done: int, total: int, unit: str) -> None:
        pct = 100.0 * done / total if total else 100.0
        end = "\n" if done >= total else "\r"
        sys.stderr.write(f"mmcsim: {done}/{total} {unit} ({pct:.0f}%){end}")
        sys.stderr.flush()


def simulate(
    model: Model,
    t: Any,
    u: Any,
    dt: float,
    backend: str = "cpu",
    precision: str = "f64",
    *,
    hold: str = "foh",
    omega: Any = None,
    zeta: Any = None,
    threads: Optional[int] = None,
    progress: ProgressArg = None,
) -> Simulation:
    """Open-loop response of `model` to sampled inputs (``mmcsim simulate``).

    The inputs are piecewise linear between their samples and are sampled every `dt` from
    ``t[0]``; each mode advances by its exact step under the hold; the outputs are the
    displacements at the model's output DOFs, from rest.

    Parameters
    ----------
    model : Model
        The modal model.
    t : array_like, shape (samples,)
        Sample times of `u`, s, strictly increasing.
    u : array_like, shape (samples, inputs) or (cases, samples, inputs)
        Input histories, one column per input DOF of `model` (in ``model.inputs`` order).
        Any real dtype, any strides (converted to contiguous float64).
    dt : float
        Integration step, s.
    backend : {"cpu", "reference", "gpu", "auto"}
        The backend, as ``--backend``.
    precision : {"f64", "f32"}
        The arithmetic precision, as ``--precision``.
    hold : {"foh", "zoh"}
        First-order (linear) or zero-order hold of the inputs over a step.
    omega, zeta : array_like, shape (modes,) or (cases, modes), optional
        Per-case circular frequencies (rad/s) and damping ratios replacing the model's: a
        Monte Carlo over modal parameters is one call.
    threads : int, optional
        CPU threads (default: all cores).
    progress : callable, True or tqdm-like, optional
        Progress in steps: ``progress(done, total, unit)``; ``True`` draws a tqdm bar.

    Returns
    -------
    Simulation
        ``(t, y)``: output times ``[steps + 1]`` and outputs ``[steps + 1, outputs]``, or
        ``[cases, steps + 1, outputs]`` when `u` is 3-D or `omega`/`zeta` are per case.

    Raises
    ------
    MmcError
        Bad arrays (shape, dtype, non-finite values), a bad option, or a backend failure;
        ``field`` names the argument.
    """
    t_out, y = _native.simulate(
        model,
        t,
        u,
        float(dt),
        backend=backend,
        precision=precision,
        hold=hold,
        omega=omega,
        zeta=zeta,
        threads=threads,
        progress=_progress(progress),
    )
    return Simulation(t_out, y)


def jitter(
    signal: Any, dt: float, windows: Sequence[float] = DEFAULT_WINDOWS_S
) -> Dict[str, np.ndarray]:
    """Sliding-window peak-to-peak and RMS jitter of sampled signals (docs/jitter.md).

    Parameters
    ----------
    signal : array_like, shape (..., samples)
        Signals sampled every `dt`; the last axis is time, leading axes are independent
        signals (cases, outputs).
    dt : float
        Sample interval, s.
    windows : sequence of float
        Window lengths, s (each at least one sample interval).

    Returns
    -------
    dict
        ``window_s [windows]``; ``peak_to_peak`` and ``rms``, shape ``(..., windows)``, the
        largest over every window position, in the signal's unit; ``peak_to_peak_bounds``
        and ``rms_bounds`` ``(..., windows, 2)``: a rigorous bracket ``[lo, hi]`` of the true
        value when the meter's bounded memory made it approximate, else ``[value, value]``;
        ``clamped`` ``(..., windows)`` bool: the record is shorter than the window, so the
        whole record was the only window.
    """
    return _native.jitter(signal, float(dt), [float(w) for w in windows])


def _scenario_source(obj: Any) -> Any:
    """A path as ``str`` (``os.PathLike`` accepted) or a mapping as a ``dict``."""
    if isinstance(obj, Mapping):
        return dict(obj)
    return os.fspath(obj)


def run_scenario(
    scenario: Union[PathLike, Mapping[str, Any]],
    *,
    history_every: int = 10,
    backend: str = "cpu",
    precision: str = "f64",
    threads: Optional[int] = None,
    progress: ProgressArg = None,
    base_dir: Optional[PathLike] = None,
) -> ScenarioResult:
    """Runs one MMC study case, as ``mmcsim run`` does (docs/scenarios.md).

    Parameters
    ----------
    scenario : path or dict
        A scenario file, or its contents as a dict (the TOML file's tables and keys);
        a dict's relative paths (``model``) resolve against `base_dir`.
    history_every : int
        Keep every n-th step of the histories (as ``--history-every``).
    backend, precision, threads
        As for :func:`simulate`.
    progress : callable, True or tqdm-like, optional
        Progress in steps.
    base_dir : path, optional
        The folder a dict's relative paths resolve against (default: the working directory).

    Returns
    -------
    ScenarioResult
        ``(jitter, table, histories)``; the numbers equal ``mmcsim run``'s bit for bit.
    """
    text, table, hist = _native.run_scenario(
        _scenario_source(scenario),
        history_every=history_every,
        backend=backend,
        precision=precision,
        threads=threads,
        progress=_progress(progress),
        base_dir=None if base_dir is None else os.fspath(base_dir),
    )
    return ScenarioResult(json.loads(text), table, hist)


def _column(values: Sequence[str]) -> np.ndarray:
    """A CSV column as float64 when every value reads as a number (empty: NaN), else str."""
    try:
        return np.array([float(v) if v != "" else np.nan for v in values], dtype=np.float64)
    except ValueError:
        return np.array(values, dtype=str)


def study(
    study: Union[PathLike, Mapping[str, Any]],
    out: PathLike,
    *,
    backend: str = "cpu",
    precision: str = "f64",
    threads: Optional[int] = None,
    shard: Optional[str] = None,
    resume: bool = False,
    batch: Optional[int] = None,
    memory_gb: Optional[float] = None,
    require: Sequence[str] = (),
    progress: ProgressArg = None,
    base_dir: Optional[PathLike] = None,
    as_pandas: Optional[bool] = None,
) -> Any:
    """Runs a sweep or Monte Carlo study, as ``mmcsim study`` does (docs/studies.md).

    Every output file of the command line is written into `out` (``cases.csv``,
    ``summary.json``, figures); the per-case table is returned.

    Parameters
    ----------
    study : path or dict
        A study file, or its contents as a dict (its ``scenario`` path resolves against
        `base_dir`).
    out : path
        Output directory.
    backend, precision, threads
        As for :func:`simulate`.
    shard : str, optional
        ``"k/K"``: run the k-th of K shards (``--shard``).
    resume : bool
        Keep the finished chunks of an earlier run into `out` (``--resume``).
    batch : int, optional
        The most cases per batch (``--batch``).
    memory_gb : float, optional
        The memory a batch may use, GiB (``--memory-gb``).
    require : sequence of str
        Requirements ``OUTPUT@WINDOW<LIMIT`` (``--require``).
    progress : callable, True or tqdm-like, optional
        Progress in cases.
    base_dir : path, optional
        The folder a dict's relative paths resolve against.
    as_pandas : bool, optional
        Return a pandas DataFrame (default: when pandas is installed); never required.

    Returns
    -------
    dict of numpy.ndarray or pandas.DataFrame
        ``cases.csv``'s columns (numbers as float64 with the file's exact bits, labels as
        str), in the file's column order.
    """
    header, rows = _native.study_table(
        _scenario_source(study),
        os.fspath(out),
        backend=backend,
        precision=precision,
        threads=threads,
        shard=shard,
        resume=resume,
        batch=batch,
        memory_gb=memory_gb,
        require=list(require),
        progress=_progress(progress),
        base_dir=None if base_dir is None else os.fspath(base_dir),
    )
    columns = {name: _column([r[i] for r in rows]) for i, name in enumerate(header)}
    if as_pandas is None:
        try:
            import pandas  # noqa: F401
        except ImportError:
            as_pandas = False
        else:
            as_pandas = True
    if as_pandas:
        import pandas as pd

        return pd.DataFrame(columns)
    return columns


def gpu_info() -> str:
    """The GPU adapters with their features and limits, as ``mmcsim gpu info`` prints them.

    Raises
    ------
    MmcError
        When no GPU adapter can be listed.
    """
    return _native.gpu_info()
