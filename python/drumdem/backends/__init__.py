"""Other engines behind the same Engine interface as :class:`drumdem.engine.NativeEngine`.

- :mod:`drumdem.backends.yade`: the drum built in stock YADE 2023.02a (Debian), SPEC §13.
  ``YadeEngine(config, threads)``; YADE is imported headless (no TCP/XML-RPC servers).
- :mod:`drumdem.backends.yade_checks`: YADE's own restitution and sliding measurements, the
  set-ups of :mod:`drumdem.validate`, for a number-by-number comparison.
- :mod:`drumdem.backends.yade_bench`: particle-steps per second of the YADE drum (SPEC §12).
"""
