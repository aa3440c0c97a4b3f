"""Paper 003: a coded sphere artefact tracked by three or more cameras."""
