"""The application wiring the commands call: rigs (hardware, dry run, twin), sessions, live view, reports."""
