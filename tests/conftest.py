from threadpoolctl import threadpool_limits

# As the CLI and the workers do: small matrices, single-threaded BLAS (thermopt_core/_blas.py).
_BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")
