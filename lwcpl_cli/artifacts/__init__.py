"""HDF5 artifacts: one module per artifact kind, the common machinery in :mod:`.hdf5`."""
