"""KLSAC learning core: ALD kernel features, LS2BR critic, SAC actor (pure numpy/torch, no ROS).

Modules: :mod:`.config` (typed YAML config), :mod:`.kernel` (ALD dictionary, Eqs. 1-7),
:mod:`.critic` (LS²BR, Eqs. 11-19), :mod:`.actor` (Eqs. 20-23), :mod:`.buffer`,
:mod:`.agent` (Algorithm 2), :mod:`.policy` (inference only), :mod:`.training`, :mod:`.cli`.
"""

__version__ = "0.1.0"
