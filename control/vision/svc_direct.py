"""A fitted SVC's predict as one call into its LIBSVM model, without scikit-learn's per-call checks.

`SVC.predict` on a few rows spends most of its time validating them (fitted? feature names? dtype, order,
finiteness?) before it calls `sklearn.svm._libsvm.predict` with the model's arrays. `DirectSVCPredict` makes
that same call with the same arguments, on rows the caller has already made C-ordered, finite float64 of the
fitted width: the same labels, bit for bit. Only for the models it can reproduce exactly (a dense fit on a
named kernel, no tie breaking); `of` gives None for any other, and the caller keeps `SVC.predict`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:  # scikit-learn's private LIBSVM wrapper: without it (a moved module) the caller keeps SVC.predict
    from sklearn.svm import _libsvm
    from sklearn.svm._base import LIBSVM_IMPL
except ImportError:  # pragma: no cover - depends on the installed scikit-learn
    _libsvm = None
    LIBSVM_IMPL = ()


#: the LIBSVM types whose predict is a class index, which `SVC.predict` (and NuSVC's) maps through `classes_`
_CLASSIFIERS = ("c_svc", "nu_svc")


class DirectSVCPredict:
    """`svm.predict(x)` for a fitted SVC `svm`, by the call its `_dense_predict` makes."""

    def __init__(self, svm: Any) -> None:
        self._svm = svm
        self._classes = svm.classes_
        self.n_features = int(svm.n_features_in_)
        self._model = (svm.support_, svm.support_vectors_, svm._n_support, svm._dual_coef_, svm._intercept_,
                       svm._probA, svm._probB)
        self._params = {"svm_type": LIBSVM_IMPL.index(svm._impl), "kernel": svm.kernel, "degree": svm.degree,
                        "coef0": svm.coef0, "gamma": svm._gamma, "cache_size": svm.cache_size}

    @classmethod
    def of(cls, svm: Any) -> DirectSVCPredict | None:
        """The direct predict of a fitted `svm`, or None when it is not one `SVC.predict` reduces to this call
        for (not a fitted C- or nu-SVC, a sparse fit, a callable or precomputed kernel, tie breaking, a
        scikit-learn without the LIBSVM wrapper or the fitted attributes this reads)."""
        if _libsvm is None or getattr(svm, "_impl", None) not in _CLASSIFIERS or not hasattr(svm, "support_"):
            return None
        try:
            if callable(svm.kernel) or svm.kernel == "precomputed" or svm._sparse:
                return None
            if svm.break_ties:  # argmax of the decision function, or (with "ovo") an error
                return None
            return cls(svm)
        except AttributeError:  # another scikit-learn's private layout
            return None

    def serves(self, svm: Any) -> bool:
        """True while this is `svm`'s predict: the same estimator, not refitted since (a fit makes new arrays)."""
        return svm is self._svm and svm.support_vectors_ is self._model[1] and svm.classes_ is self._classes

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Class labels of `x`: C-ordered finite float64 rows of `n_features` columns (the caller checks)."""
        y = _libsvm.predict(x, *self._model, **self._params)
        return self._classes.take(np.asarray(y, dtype=np.intp))
