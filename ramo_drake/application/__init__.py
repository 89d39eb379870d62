"""The bin-picking application: the reactive pipeline and the pick sequencer
around the station, the whole Diagram (`MakeRamoStation`), the run report, the
seeded evaluation campaigns, the benchmarks and demonstration recording."""
