"""What the ``mgrs`` commands do, as library functions: simulate to a file, estimate, compare,
sweep, the drag-free loop (``loop``), the error budget (``error_budget``) and the benchmarks.

The command line (:mod:`mgrs_fmu.cli`) parses arguments and prints; everything else is here.
Figures go through :mod:`.plots`; TOML files through :mod:`mgrs_fmu.io.tomlfiles`.
"""
