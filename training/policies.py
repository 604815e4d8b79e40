"""Custom SB3 policy pieces for pin_env (filled in by the training work)."""
