"""ICESat-2 ATL06 land-ice granules (HDF5), one batch per beam, with along-track distance."""

from __future__ import annotations

from pathlib import Path

from ..io.points import HDF5_SIGNATURE
from .base import Batch
from .cloud import CloudSource

HDF5_SUFFIXES = (".h5", ".hdf5", ".he5")


class Atl06Source(CloudSource):
    """Granule heights are read as stored (ellipsoidal): the register and profile steps subtract
    the granule's own geoid and tide themselves when asked, exactly once."""

    kind = "atl06"
    sensor = "ICESat-2 ATL06"
    noun = "granule"
    z0_error_m = 0.52  # the upper end of ATL06's standard errors (paper §3.2)
    along_track = True
    granule_corrections = True

    @classmethod
    def sniff(cls, path: Path, head: bytes) -> bool:
        from ..io.points import is_atl06

        return head[:8] == HDF5_SIGNATURE and (path.suffix.lower() in HDF5_SUFFIXES or is_atl06(path))

    def _chunks(self, box):
        from ..io.points import read_atl06

        k = max(int(self.options.subsample), 1)
        for b in read_atl06(self.path, self.options.beams, box, stats=self.stats):
            self.beam_info.append({"beam": b.name, "strength": b.strength,
                                   "n_segments": b.n_segments, "n_good_in_box": b.n_good})
            yield Batch(b.x[::k], b.y[::k], b.z[::k], b.t[::k], b.geoid[::k], b.tide[::k],
                        b.x_atc[::k], b)
