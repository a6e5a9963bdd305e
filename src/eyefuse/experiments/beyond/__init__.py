"""Beyond the paper: failure modes of a camera, every method against the Cramér–Rao bounds."""
