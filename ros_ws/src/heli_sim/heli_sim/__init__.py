"""3-DOF laboratory helicopter simulator (thesis ch. 6): physics and fidelity levels.

The helicopter model and its plant node land with the helicopter issue; this
package is the ament_python home they go into.
"""
