"""Tournaments between trained teams: cross-play matrices and disruptive adversaries, parallel and cached."""
