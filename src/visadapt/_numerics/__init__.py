"""The private numerical backend of visadapt: kernels compiled or not (:mod:`.jit`), small
linear algebra (:mod:`.linalg`) and the rank-revealing tools (:mod:`.rank`). Imported by the
math packages; not part of the public API."""
