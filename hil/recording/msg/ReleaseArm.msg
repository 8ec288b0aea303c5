# First step of the two-step payload release (hil/cmd/release/arm, then hil/cmd/release).
# Arms the relay driver for a short window if token equals the challenge it last published in
# RelayState and the stamp is fresh. stamp: bus time at which the command was sent.
builtin_interfaces/Time stamp

uint32 token  # must equal RelayState.challenge; each challenge arms at most once
