"""minisim: a discrete-event simulator of the social robot Mini learning to keep itself well."""

__version__ = "0.1.0"
