"""The scenario and every setting in it, as typed dataclasses read from YAML and
checked field by field (`scenario`, `catalog`, `perception`, `suction`), the project's
input error, and atomic file writes. Imports nothing else of the project."""
