"""Hardware-in-the-loop side: the compiled firmware in the loop (SIL), the virtual test rig,
measurement sets, and the diagnosis of what the design model misses. Uses ``codegen``."""
