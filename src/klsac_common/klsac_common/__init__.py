"""Helpers shared by every KLSAC node (one home each): :mod:`.params` (``ParamSpec``,
``declare_parameters``) and :mod:`.geometry` (rigid transforms, quaternions ``(x, y, z, w)``).
Imports numpy only; no other project package."""
