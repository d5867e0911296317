"""Record the bus into MCAP files and replay them (docs/record-replay.md)."""
