"""The firmware built and run off the board: host builds with gcc (shared library for ctypes
and the SIL, executables, sanitizer builds), the ctypes binding, and the Cortex-M4 cross build
with its emulation and cycle accounting."""
