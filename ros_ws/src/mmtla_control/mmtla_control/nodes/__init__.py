"""ROS 2 nodes: thin shells that declare parameters, convert messages and call the core.

The loop's nodes, each a module-level ``rclpy.node.Node`` subclass with a ``main``:
``ekf_node.EkfNode``, ``bank_node.EstimatorBankNode``,
``weights_node.SecondLevelWeightsNode``, ``controller_node.ControllerNode`` and
``plant_node.PlantNode`` (its ``main`` in ``trms_sim`` / ``heli_sim``). What they share,
one concept per module: ``topics`` (names, QoS, the ``cmd`` decoder), ``params``
(parameter tables), ``parameter_trace`` (tunable values and live changes, stamped
with the step they took effect), ``parts`` (the scenario and the core objects of a scheme),
``sequencing`` (lockstep order of two streams), ``diagnostics``, ``matching``
(readiness), ``event_handlers``, ``clock``, ``executors``, ``process`` (real-time
process settings), ``spin`` (the main loop and shutdown), ``start_service`` (the
plant's start client) and ``trace`` (per-hop timing).
"""
