"""Online estimators of the monitor, each a small
stateful object updated once per cycle, SI units, with a validity flag:

* :mod:`.filters` - low-pass and filtered derivative (state-variable filter);
* :mod:`.torques` - propulsion torque (engine through the driveline with the
  gear reported or inferred, or an e-axle torque), brake torque per wheel/axle;
* :mod:`.forces` - vertical axle loads, longitudinal and lateral axle forces,
  utilization;
* :mod:`.speed` - vehicle speed fused from wheel speeds, ax and ground speed;
* :mod:`.sideslip` - side-slip EKF blending the tire model and kinematics;
* :mod:`.bank` - all of them wired together: ``EstimatorBank.update(snapshot)
  -> Estimates``.
"""
