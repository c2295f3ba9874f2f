"""Statistics, tables and figures for papers, from cross-play and disruption results."""
