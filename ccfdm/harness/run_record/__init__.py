"""A run directory's records, one module per part, all standard library (the analysis reads runs with them,
without torch):

    layout   the files' names, the one path of a run, finding runs below a folder
    disk     the one atomic write of the suite; what counts as a full disk
    logs     the CSV logs' columns (eval.csv, train.csv) and their readers
    record   `RunRecord`, the one writer of a run's records through its life, and the CSV logs' writer; meta.json
             sealed by a digest of its own fields, and the digests of the record files a checkpoint vouches for
"""
