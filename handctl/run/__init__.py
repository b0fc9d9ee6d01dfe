"""The runs: an episode of plant and controller (:mod:`.episode`), sweeps over
conditions and seeds (:mod:`.sweep`), the experiments' schedules (:mod:`.scenarios`),
replays of a run (:mod:`.replay`), and what a run writes and records (:mod:`.outputs`,
:mod:`.provenance`)."""
