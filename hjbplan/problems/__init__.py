"""Problem builders around :class:`~hjbplan.World`: costs (:mod:`.costs`), boundary variants
(:mod:`.boundary`), configuration spaces (:mod:`.configspace`), procedural maps (:mod:`.mapgen`)
and incremental re-planning (:mod:`.incremental`)."""
