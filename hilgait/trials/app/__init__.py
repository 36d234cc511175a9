"""The application wiring the commands call: hardware (the rig a session drives: the robot, the dry run, the twin), sessions, live view, reports."""
