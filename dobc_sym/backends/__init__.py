"""Code-generation backends: leaves of the pipeline that only read a Derivation."""
