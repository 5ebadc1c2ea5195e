"""The MCAP trace: JSON messages with one JSON Schema per topic, for Foxglove and Lichtblick.

:mod:`.schemas` names the topics and their schemas, :mod:`.writer` is an event subscriber that
writes them (in a second process, :mod:`.writing_process`), through :mod:`.core` (records in,
file out) with :mod:`.drive_points` (the lossless drive points, D-1) and
:mod:`.record_messages` (every other record's messages) on :mod:`.robot_state`, with
:mod:`.overview` for the per-minute and per-hour summaries and :mod:`.mcapfile` for the file
itself; :mod:`.recover` salvages a killed run's
``.part`` file and :mod:`.inspect` reads a trace back, through :mod:`.reading` (chunk by
chunk, a damaged chunk skipped and named). Nothing here asks the simulation
anything: it sees event records and the config.
"""
