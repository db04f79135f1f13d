"""The stability monitors, each updated once
per cycle and always reported:

* :mod:`.lookup` - stability-region lookup monitor (the phase-portrait table);
* :mod:`.rear_slip` - rear-axle side-slip limit monitor (tire peak or constant);
* :mod:`.envelope` - stable handling envelope (comparison, gates if configured);
* :mod:`.phase_plane` - beta / beta-dot phase plane (comparison, gates if configured).
"""
