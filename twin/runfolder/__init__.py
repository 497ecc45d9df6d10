"""The run folder: its layout, its CSV and JSON files, the writers of twin, streamed and hardware runs, and the reader."""
