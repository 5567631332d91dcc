"""Pieces shared by the algorithms of sb3-cdcem."""
