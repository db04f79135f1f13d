"""The stability monitors (design 04-monitor.md 4.2-4.3b), each updated once
per cycle and always reported:

* :mod:`.lookup` - stability-region lookup monitor (the phase-portrait table);
* :mod:`.rear_slip` - rear-axle side-slip limit monitor (tire peak or constant);
* :mod:`.envelope` - stable handling envelope (comparison, gates if configured);
* :mod:`.phase_plane` - beta / beta-dot phase plane (comparison, gates if configured).
"""
