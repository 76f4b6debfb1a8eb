"""The wire contract: drive.dbc, frame packing/unpacking with E2E protection, bus specs."""
