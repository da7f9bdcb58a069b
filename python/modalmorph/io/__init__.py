"""Stage 6: VTK readers and writers, the JSON report and the pictures."""
