"""`sea monitor`: the live terminal dashboard of a running daemon, in its own process.

state.py keeps what the dashboard knows (status, a telemetry window, rates); view.py renders it
to screen lines (pure); plot.py draws braille plots; screen.py and terminal.py put lines on the
terminal cheaply; app.py is the event loop (keys, connection, reconnection).
"""
