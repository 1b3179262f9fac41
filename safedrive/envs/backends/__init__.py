"""The simulator backends: each public module here is one backend and names its class ``BACKEND``
(:func:`safedrive.envs.backend.registry`)."""
