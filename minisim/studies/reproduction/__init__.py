"""The paper's claims checked over many seeds and readings of the model: :mod:`.reproduce` runs
it (:mod:`.readings`, :mod:`.plan`) and writes it (:mod:`.claims`, :mod:`.values`,
:mod:`.figures`, :mod:`.report`)."""
