"""Twin Rotor MIMO System simulator (thesis ch. 5): physics and fidelity levels.

The TRMS model and its plant node land with the TRMS issue; this package is the
ament_python home they go into.
"""
