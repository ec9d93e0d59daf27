"""Offline analysis: reports, identification and cornering limits from bags/CSV."""
