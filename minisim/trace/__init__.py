"""The MCAP trace: JSON messages with one JSON Schema per topic, for Foxglove and Lichtblick.

:mod:`.schemas` names the topics and their schemas, :mod:`.writer` is an event subscriber that
writes them (in a second process), with :mod:`.overview` for the per-minute and per-hour
summaries and :mod:`.mcapfile` for the file itself; :mod:`.recover` salvages a killed run's
``.part`` file and :mod:`.inspect` reads a trace back. Nothing here asks the simulation
anything: it sees event records and the config.
"""
