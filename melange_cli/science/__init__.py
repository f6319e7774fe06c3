"""The science on arrays (no files): offsets and the sea-level check (:mod:`.register`), the
profile and Z0 (:mod:`.profile`), thickness and force (:mod:`.physics`), point-in-region and
track geometry (:mod:`.points`), advance/retreat (:mod:`.classify`), the summary by state
(:mod:`.summary`)."""
