"""The pipeline: one register, one profile, one fused run and one batch driver for every source.

* :mod:`.register` -- offset to a mosaic on stable rock, geoid, tide, sea-level check.
* :mod:`.profile` -- distance × elevation density, mode profile, Z0.
* :mod:`.force` -- thickness H0 and force per width F/W from Z0.
* :mod:`.run` -- the steps above fused, reading each block of the source once.
* :mod:`.catalog`, :mod:`.timeseries` -- many sources, one row each.

Each pass is a consumer with ``add(batch)``: a step feeds its own consumer, the fused run feeds
both from the same batches (:func:`.passes.feed`).
"""
