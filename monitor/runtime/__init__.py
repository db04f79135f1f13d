"""The daemon and what it needs on the car: the monitor core, the cycle
scheduler, the bus link, systemd notification and health metrics. Imports
neither matplotlib, the simulator (monitor.sim) nor the replay (monitor.replay)."""
