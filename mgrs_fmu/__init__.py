"""FMU harness, HDF5 I/O and the mgrs command line."""
