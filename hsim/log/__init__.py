"""The episode log: message types, the MCAP writer, the writer process and the reader.

- :mod:`hsim.log.messages`: hsim's own message dataclasses (their JSON schemas are generated).
- :mod:`hsim.log.writer`: :class:`~hsim.log.writer.EpisodeLogger`, one MCAP file per episode.
- :mod:`hsim.log.logfile`: the file it writes through (a failed write kept and raised once; the ENOSPC test hook).
- :mod:`hsim.log.process`: the same logger run in a writer process beside the physics.
- :mod:`hsim.log.reader`: :func:`~hsim.log.reader.read_episode`, typed records back.
"""
