"""The paper's claims checked over many seeds and readings of the model
(:mod:`.readings`, :mod:`.reproduce`, :mod:`.figures`)."""
