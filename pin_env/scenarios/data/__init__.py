"""The packaged scenario files (JSON), read by :func:`pin_env.scenarios.load_scenario`."""
