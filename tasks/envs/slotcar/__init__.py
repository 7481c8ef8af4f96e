"""The slot-car task: ``SlotCarEnv`` (``mahowald/SlotCar-v0``), its tracks and car dynamics, and the
controllers that race it (classical tracker + evolved throttle profile, spiking network, "human")."""
