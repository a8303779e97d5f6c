"""Other engines behind the same Engine interface as :class:`drumdem.engine.NativeEngine`.

- :mod:`drumdem.backends.yade`: the drum built in stock YADE 2023.02a (Debian), README, the stock-YADE backend.
  ``YadeEngine(config, threads)``; YADE is imported headless (no TCP/XML-RPC servers).
- :mod:`drumdem.backends.yade_checks`: YADE's own restitution and sliding measurements, the
  set-ups of :mod:`drumdem.validate`, for a number-by-number comparison.
- :mod:`drumdem.backends.yade_bench`: particle-steps per second of the YADE drum (docs/commands.md, bench).
- :mod:`drumdem.backends.lammps`: the drum in Debian's LAMMPS 29Sep2021 (``lmp``, MPI),
  ``LammpsEngine(config, ranks, workdir)``, one persistent LAMMPS process driven through a pipe.
- :mod:`drumdem.backends.lammps_checks`: LAMMPS's restitution, sliding and tangential force
  against validate's references, and the facts about this LAMMPS build the backend relies on.
- :mod:`drumdem.backends.lammps_crosscheck`: surface profiles, native vs LAMMPS, bin by bin.
- :mod:`drumdem.backends.lammps_bench`: particle-steps per second of the LAMMPS drum.
- :mod:`drumdem.backends.lammps_cluster`: one large drum on a cluster (deck here, frames back).
"""
