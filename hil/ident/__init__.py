"""Identification from measured data: measurement sets (read, validated), the closed-loop FRF
estimate, the candidate effects, the fit and selection, the report and ``extended.toml``. Reads
data from disk only; never imports :mod:`hil.sim`."""
