"""The fleet over Eclipse Zenoh: a vehicle agent on each robot (agent.py), consoles
anywhere (console.py) seeing each vehicle through a RemoteLink (remote.py); the keys and
their quality of service (keys.py), the payloads (codec.py), the configurations
(zconfig.py)."""
