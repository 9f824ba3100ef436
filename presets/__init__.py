"""Preset files: one short runnable case per file (see solver/presets.py)."""
