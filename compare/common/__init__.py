"""What every experiment shares: fixture paths and measures (experiments), the report, figure
writing (plotting), and the importers that made fixtures/observations (fixture_import)."""
