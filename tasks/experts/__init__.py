"""Scripted demonstrators, one per task family. Each is a Policy over privileged simulator state."""
