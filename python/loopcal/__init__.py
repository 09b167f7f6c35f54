"""loopcal: kinematic calibration of robots, with the speed of its Rust core.

Every calibration is a closed loop (Hollerbach & Wampler): the robot's joints and the
instrument or passive constraint form a loop whose closure equations are stacked over poses
and solved by least squares. The functions mirror the command line:

- ``calibrate(setup, out=None)``: a setup TOML and its CSV data -> ``result.json`` as a dict;
- ``calibrate_arrays(setup, q, measured, validation=None, out=None)``: the same from arrays;
- ``simulate(setup, poses, seed=1, out="loopcal-sim")``: a synthetic campaign;
- ``index(mechanism, parameters=None)``: the calibration index C = S - M.

Bad input raises ``InputError`` (a ``ValueError``) with the command's one-line message; an
unsolvable problem raises ``SolveError``.
"""

from ._loopcal import InputError, SolveError, __version__, calibrate, calibrate_arrays, index, simulate

__all__ = ["calibrate", "calibrate_arrays", "simulate", "index", "InputError", "SolveError", "__version__"]
