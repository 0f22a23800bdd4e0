"""One router per resource: cases, sweeps, health, the page."""
