"""The household as SimPy processes: people coming and going, perception, the music player."""
