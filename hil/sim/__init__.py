"""Software in the loop: the compiled firmware stepped against the exact sampled plant, the SIL
experiments and report, and the virtual test rig that records measurement sets."""
