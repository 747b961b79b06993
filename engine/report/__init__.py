"""Readers of a stored run: summary and why, the live view, plots, pictures, HTML."""
