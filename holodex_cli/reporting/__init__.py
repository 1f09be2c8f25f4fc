"""Turning sweep results into tables, figures and a report (``holodex report``)."""
