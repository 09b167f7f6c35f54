"""Type stubs of loopcal (the Rust extension `loopcal._loopcal`)."""

from os import PathLike
from typing import Any, Dict, Optional, Sequence, Tuple, Union

_Path = Union[str, "PathLike[str]"]
_Rows = Union[Sequence[Sequence[float]], Any]  # a 2-D numpy array or nested lists

__version__: str

class InputError(ValueError):
    """Bad input; the message names the file and the line or field at fault."""

class SolveError(RuntimeError):
    """A well-formed problem that cannot be solved."""

def calibrate(setup: _Path, out: Optional[_Path] = None) -> Dict[str, Any]:
    """Calibrates a setup on its CSV data; returns result.json's contents, `warnings` and
    `arrays` (names, estimate, std, covariance as numpy arrays)."""

def calibrate_arrays(
    setup: _Path,
    q: _Rows,
    measured: _Rows,
    validation: Optional[Tuple[_Rows, _Rows]] = None,
    out: Optional[_Path] = None,
) -> Dict[str, Any]:
    """Calibrates a setup on arrays: q (poses x joints) and measured (poses x the kind's CSV
    columns), in the setup's units."""

def simulate(setup: _Path, poses: int, seed: int = 1, out: _Path = "loopcal-sim") -> Dict[str, Any]:
    """Writes a synthetic campaign into `out`; returns the `simulate --json` summary."""

def index(mechanism: _Path, parameters: Optional[int] = None) -> Dict[str, Any]:
    """The calibration index of a mechanism file (as `loopcal index --json`)."""
