"""Phase portraits and the stability-region table (design 03-stability-regions.md)."""
