"""The benchmark sections, one module each (see core/bench/section.py)."""
