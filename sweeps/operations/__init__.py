"""Operations: how runs get machines and land in results/ (the CPU campaign, GPU windows, the offline bundle and
wheelhouse, the import of a window's records, and `landing`, the one writer of run records into results/runs)."""
