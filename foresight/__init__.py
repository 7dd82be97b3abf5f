"""Foresight (placeholder, replaced by the front door in the next step)."""
