"""One lock for every .npy/.npz read that may run in a loader's thread pool.

numpy parses an array's header with `ast.literal_eval`, and CPython 3.11's AST constructor
keeps its recursion depth in state the threads share: two parses at once can fail with
"SystemError: AST constructor recursion depth mismatch" (python/cpython#106905). The headers
are tiny, so holding this lock while reading costs the photo loads nothing measurable."""

import threading

NPY_HEADER_LOCK = threading.Lock()
