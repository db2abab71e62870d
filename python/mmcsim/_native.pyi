"""Type stubs of the extension module ``mmcsim._native`` (the Rust bindings).

Users call the wrappers in :mod:`mmcsim`; these are the functions they call.
"""

from os import PathLike
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str
ARCSEC_PER_RAD: float

_Path = Union[str, PathLike[str]]
_Progress = Optional[Callable[[int, int, str], Any]]
_Dof = Union[str, Tuple[str, str]]

class MmcError(Exception):
    """An mmcsim error: the command line's one-line message (``str(e)``).

    Attributes
    ----------
    field : str or None
        The file and field (or the argument) that is wrong; None for failures that are not
        the input's (a lost GPU, a numerical failure).
    exit_code : int
        The command line's exit status for this error (2: the input, 1: the machine,
        130: interrupted).
    """

    field: Optional[str]
    exit_code: int

class Model:
    """A modal model: circular frequencies ``omega`` (rad/s), damping ratios ``zeta`` and
    mass-normalised mode shapes at named input and output DOFs."""

    @staticmethod
    def load(path: _Path) -> "Model":
        """Loads a model: its ``model.toml``, or the directory holding it.

        Parameters
        ----------
        path : path
            The manifest or its directory (docs/model-format.md).

        Returns
        -------
        Model

        Raises
        ------
        MmcError
            The file and field that is wrong.
        """
    @staticmethod
    def from_arrays(
        omega: npt.ArrayLike,
        zeta: npt.ArrayLike,
        phi_in: npt.ArrayLike,
        phi_out: npt.ArrayLike,
        inputs: Sequence[_Dof],
        outputs: Sequence[_Dof],
        name: str = "model",
    ) -> "Model":
        """A model from arrays, checked as a model file is.

        Parameters
        ----------
        omega : array_like, shape (modes,)
            Circular frequencies, rad/s (0 for rigid modes).
        zeta : array_like, shape (modes,)
            Damping ratios.
        phi_in : array_like, shape (inputs, modes)
            Mode shapes at the input DOFs.
        phi_out : array_like, shape (outputs, modes)
            Mode shapes at the output DOFs.
        inputs, outputs : sequence of str or (str, str)
            DOF names, or ``(name, unit)`` pairs (default units ``N*m`` and ``rad``).
        name : str
            Model name.
        """
    @staticmethod
    def import_nastran(
        results: _Path,
        dofs: _Path,
        damping: Union[float, str],
        rigid_tol: float = 0.01,
        subcase: Optional[int] = None,
        mass_from: Optional[_Path] = None,
        name: Optional[str] = None,
    ) -> "Model":
        """Imports NASTRAN normal modes (F06, or punch with real eigenvectors), as
        ``mmcsim model import-nastran`` does (docs/models.md).

        Parameters
        ----------
        results : path
            The F06 or punch file.
        dofs : path
            The DOFS.toml binding grid points and components to named DOFs.
        damping : float or str
            One ratio for every mode, or a damping table file.
        rigid_tol : float
            Modes below this frequency, Hz, are rigid.
        subcase : int, optional
            The subcase to read (default: the only one).
        mass_from : path, optional
            An F06 to read the generalized masses from.
        name : str, optional
            Model name.
        """
    def export(self, dir: _Path) -> None:
        """Writes the interchange export ``dir/model.npz`` + ``dir/model.json``."""
    def save(self, dir: _Path) -> None:
        """Writes the model in the model format (``dir/model.toml`` + arrays)."""
    @property
    def name(self) -> str: ...
    @property
    def n_modes(self) -> int: ...
    @property
    def omega(self) -> np.ndarray:
        """Circular frequencies, rad/s, ``(modes,)``."""
    @property
    def zeta(self) -> np.ndarray:
        """Damping ratios, ``(modes,)``."""
    @property
    def phi_in(self) -> np.ndarray:
        """Input mode shapes, ``(inputs, modes)``."""
    @property
    def phi_out(self) -> np.ndarray:
        """Output mode shapes, ``(outputs, modes)``."""
    @property
    def inputs(self) -> List[str]: ...
    @property
    def outputs(self) -> List[str]: ...
    @property
    def input_units(self) -> List[str]: ...
    @property
    def output_units(self) -> List[str]: ...
    @property
    def import_report(self) -> Optional[str]:
        """The NASTRAN import's report (None unless imported)."""

def simulate(
    model: Model,
    t: npt.ArrayLike,
    u: npt.ArrayLike,
    dt: float,
    backend: str = "cpu",
    precision: str = "f64",
    hold: str = "foh",
    omega: Optional[npt.ArrayLike] = None,
    zeta: Optional[npt.ArrayLike] = None,
    threads: Optional[int] = None,
    progress: _Progress = None,
) -> Tuple[np.ndarray, np.ndarray]:
    """Open-loop simulation; see :func:`mmcsim.simulate`."""

def jitter(signal: npt.ArrayLike, dt: float, windows: List[float]) -> Dict[str, np.ndarray]:
    """Sliding-window jitter; see :func:`mmcsim.jitter`."""

def run_scenario(
    scenario: Union[str, Dict[str, Any]],
    history_every: int = 10,
    backend: str = "cpu",
    precision: str = "f64",
    threads: Optional[int] = None,
    progress: _Progress = None,
    base_dir: Optional[str] = None,
) -> Tuple[str, str, Dict[str, Dict[str, Any]]]:
    """One scenario case: ``(jitter.json text, jitter.txt, histories)``; see
    :func:`mmcsim.run_scenario`."""

def study_table(
    study: Union[str, Dict[str, Any]],
    out: str,
    backend: str = "cpu",
    precision: str = "f64",
    threads: Optional[int] = None,
    shard: Optional[str] = None,
    resume: bool = False,
    batch: Optional[int] = None,
    memory_gb: Optional[float] = None,
    require: List[str] = ...,
    progress: _Progress = None,
    base_dir: Optional[str] = None,
) -> Tuple[List[str], List[List[str]]]:
    """A study run into ``out``: ``cases.csv`` as ``(header, rows)`` of text; see
    :func:`mmcsim.study`."""

def gpu_info() -> str:
    """The GPU adapters; see :func:`mmcsim.gpu_info`."""
