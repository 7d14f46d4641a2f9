"""The session room: the control loop that owns the vehicle (session.py), what the
operator asks (intents.py), who may drive (control.py), the map frame (localiser.py),
what readers see (snapshot.py) and the one door the UI uses (link.py)."""
