"""The mock contact model of the page. Imported only by ``qpflip.backends.sim``."""
