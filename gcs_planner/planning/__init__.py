"""Planning: the receding-horizon cost, its compiled kernel, the RHC and LGVF planners."""
