"""Reference implementations written independently of the compiled core: the closed loops as a
user would write them by hand (numpy, a Python RK4 loop), used as benchmark baselines and as
test oracles."""
