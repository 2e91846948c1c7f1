"""Fast appends to 1-D extensible HDF5 datasets (the recording's hot path)."""

from __future__ import annotations

import h5py
import numpy as np


class Appender:
    """Append rows to an extensible dataset (unlimited first axis) through the low-level h5py API.

    The high-level ``ds[i] = x`` costs ~50 us per call (selection parsing, memory type
    construction); this costs ~15 us, which matters at one frame per few milliseconds.

    Parameters
    ----------
    ds : h5py.Dataset
        Dataset whose first axis is unlimited; a row is ``ds.shape[1:]``.
    """

    def __init__(self, ds: h5py.Dataset) -> None:
        self._id = ds.id
        self.dtype = ds.dtype
        # The file type doubles as memory type, so HDF5 does no conversion; that is
        # only correct for data already in the file's layout, hence the dtype check.
        self._mtype = ds.id.get_type()
        self.row_shape = tuple(ds.shape[1:])
        self._one = h5py.h5s.create_simple((1, *self.row_shape))

    def append(self, start: int, data: np.ndarray) -> None:
        """Extend to ``start + len(data)`` rows and write ``data`` at ``start`` (one HDF5 write).

        Raises
        ------
        TypeError
            If ``data`` is not a contiguous array of the dataset's dtype and row shape.
        """
        if data.dtype != self.dtype or data.shape[1:] != self.row_shape or not data.flags.c_contiguous:
            raise TypeError(f"append needs contiguous {self.dtype} rows of shape {self.row_shape}, "
                            f"got {data.dtype} shape {data.shape}")
        n = data.shape[0]
        zeros = (0,) * len(self.row_shape)
        self._id.set_extent((start + n, *self.row_shape))
        file_space = self._id.get_space()
        file_space.select_hyperslab((start, *zeros), (n, *self.row_shape))
        memory_space = self._one if n == 1 else h5py.h5s.create_simple((n, *self.row_shape))
        self._id.write(memory_space, file_space, data, mtype=self._mtype)

    def flush(self) -> None:
        """Flush this dataset's raw data and metadata to the file."""
        self._id.flush()
