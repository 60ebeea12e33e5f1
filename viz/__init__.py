"""Rerun recordings of mjrl episodes: MJCF geometry, body poses, costs, actions."""
