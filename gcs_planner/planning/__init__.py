"""Planning: the receding-horizon cost, its compiled kernel, RHC and LGVF, the method factory."""
