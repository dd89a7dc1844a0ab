"""The matching's certificate still to come while the caller goes on (no bpy).

core.matching.match_collections(defer_certificate=True) takes the idle warm worker that
imported cvxpy (core.warm_workers.CertificateJob) and returns the final round's matching
before its certificate, with a DeferredCertificate (MatchResult.deferred): core.pipeline
builds the dense map on that matching while the certificate runs in the worker, then keeps the
map or builds it again on the certified matching (core.dense_base.map_inputs_equal).
"""
from __future__ import annotations


class DeferredCertificate:
    """The final round's certificate running in a warm worker (core.warm_workers.CertificateJob)
    beside what the caller does with the matching it came with (MatchResult.deferred):
    `start()` sends it to the worker (result() does if need be), `result()` waits for it and
    returns the MatchResult match_collections returns without defer_certificate (the same bit
    for bit), once; `cancel()` stops the worker; `then(f)`: a DeferredCertificate whose result
    is f(this one's result) (core.proxy wraps the proxies' matching so)."""

    def __init__(self, job, finish):
        """job: the CertificateJob; finish(): the certified MatchResult, once job's answer is in."""
        self._job, self._finish, self._result = job, finish, None

    def start(self) -> "DeferredCertificate":
        self._job.start()
        return self

    def result(self):
        if self._result is None:
            self._result = self._finish()
        return self._result

    def cancel(self) -> None:
        self._job.cancel()

    def then(self, f) -> "DeferredCertificate":
        return DeferredCertificate(self._job, lambda: f(self.result()))
