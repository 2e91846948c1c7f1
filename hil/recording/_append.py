"""Fast appends to 1-D extensible HDF5 datasets (the recording's hot path)."""

from __future__ import annotations

import h5py
import numpy as np


class Appender:
    """Append rows to an extensible dataset (unlimited first axis) through the low-level h5py API.

    The high-level ``ds[i] = x`` costs ~50 us per call (selection parsing, memory type
    construction); this costs ~15 us, which matters at one frame per few milliseconds.
    With ``grow`` the extent runs ahead of the rows by up to ``grow`` rows, so most appends
    write into rows already there (no ``set_extent``, the file space reused); the rows past
    the data read as the fill value until written, and :meth:`trim` cuts the extent to the
    data (docs/recording-format.md: a reader takes the committed count from ``frames/valid``,
    which never grows ahead).

    Parameters
    ----------
    ds : h5py.Dataset
        Dataset whose first axis is unlimited; a row is ``ds.shape[1:]``.
    grow : int, default 0
        Rows allocated ahead when the extent must grow (0: the extent is always the data's).
    """

    def __init__(self, ds: h5py.Dataset, *, grow: int = 0) -> None:
        self._id = ds.id
        self.dtype = ds.dtype
        # The file type doubles as memory type, so HDF5 does no conversion; that is
        # only correct for data already in the file's layout, hence the dtype check.
        self._mtype = ds.id.get_type()
        self.row_shape = tuple(ds.shape[1:])
        self._one = h5py.h5s.create_simple((1, *self.row_shape))
        self.grow = int(grow)
        self.extent = int(ds.shape[0])  #: rows the dataset has now (data and rows grown ahead)
        self._space: h5py.h5s.SpaceID | None = None  # file space of the current extent

    def reserve(self, stop: int) -> None:
        """Make the dataset at least ``stop`` rows long (``grow`` rows ahead when it must grow)."""
        if stop > self.extent:
            self._set_extent(stop + self.grow)

    def append(self, start: int, data: np.ndarray) -> None:
        """Write ``data`` at rows ``start ..`` (one HDF5 write), first extending the dataset if
        it is shorter: to exactly ``start + len(data)`` rows, or ``grow`` rows beyond.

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
        self.reserve(start + n)
        if self._space is None:
            self._space = self._id.get_space()
        self._space.select_hyperslab((start, *zeros), (n, *self.row_shape))
        memory_space = self._one if n == 1 else h5py.h5s.create_simple((n, *self.row_shape))
        self._id.write(memory_space, self._space, data, mtype=self._mtype)

    def trim(self, stop: int) -> None:
        """Cut the extent to ``stop`` rows (the rows grown ahead, unwritten, go)."""
        if stop != self.extent:
            self._set_extent(stop)

    def flush(self) -> None:
        """Flush this dataset's raw data and metadata to the file."""
        self._id.flush()

    def _set_extent(self, rows: int) -> None:
        self._id.set_extent((rows, *self.row_shape))
        self.extent = rows
        self._space = None
