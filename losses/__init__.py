"""The SfMLearner++ objective and the SfMLearner baseline's terms, as pure functions."""
