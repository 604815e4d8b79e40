"""Training and evaluation scripts for pin_env (run from a checkout: ``python -m training.<script>``)."""
