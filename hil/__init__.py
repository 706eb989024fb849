"""The hardware-in-the-loop side, one subpackage per job (it uses ``codegen``, never the reverse):

* :mod:`hil.target`: the firmware built for the host (gcc shared library, ctypes binding,
  executables) and for the Cortex-M4 (cross build, emulation, cycle counts);
* :mod:`hil.sim`: the compiled firmware in closed loop with the plant (SIL), its experiments and
  report, and the virtual rig that writes measurement sets;
* :mod:`hil.ident`: measurement sets read and checked, the FRF estimate, the candidate effects,
  the fit and the diagnosis with its report. It never imports :mod:`hil.sim`: a measurement
  set on disk is all that passes between the rig and the diagnosis.
"""
