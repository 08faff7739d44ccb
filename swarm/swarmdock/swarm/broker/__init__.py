"""Docking-request broker: quorum claims, the request table, the aPads jobs, the data sink."""
