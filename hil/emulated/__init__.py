"""The emulated bench: emulated arms wired to their drivers, the twin, synthetic cameras, the point bench."""
