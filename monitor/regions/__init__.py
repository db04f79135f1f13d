"""Phase portraits and the stability-region table."""

#: version of the region builder's physics and classification; bump it when a
#: change alters the regions it computes (tables record it, resume checks it)
BUILDER_VERSION = "1.2"
