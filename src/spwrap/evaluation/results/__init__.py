"""A sweep's results page: evaluated (:mod:`.evaluate`), its figures (:mod:`.figures`) and
written (:mod:`.page`)."""
