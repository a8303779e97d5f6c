"""drumdem: soft-sphere DEM of the half-filled rotating drum of Taberlet, Richard & Hinch
(Phys. Rev. E 73, 050301(R), 2006), its free-surface measurements and the Λ model.

The hot loops live in the C++ module ``drumdem._drumdem`` (built from ``yade-ext/``);
Python orchestrates: config → run → measurement → comparison with the model.
"""

__version__ = "0.1.0"
