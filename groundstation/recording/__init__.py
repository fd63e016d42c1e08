"""Recording a mission to MCAP: :mod:`.writer` (the file), :mod:`.recorder` (Zenoh)."""
