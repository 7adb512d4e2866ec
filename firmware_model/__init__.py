"""The DSP firmware as it would run: the control interrupt, its bus transactions and timing."""
