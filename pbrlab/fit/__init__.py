"""Calibration from a reactor's data: the likelihood of a model's parameters, their uncertainty
(Fisher information and profile likelihoods), identifiability, and the design of the experiment
that makes them knowable.

The layer sits beside :mod:`pbrlab.optimal` (CasADi's exact derivatives through the simulator's own
RK4-in-ln-X stages). One experiment is an :class:`~pbrlab.fit.experiment.Experiment`.
"""
