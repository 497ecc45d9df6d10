"""Viewing: rerun recordings of run folders and matplotlib figures (imported only by commands that show or draw)."""
