"""The student's fast backend (the default): ``actor`` (:class:`LeanActor`, fused no-grad acting),
``lstm`` (the masked LSTM with a hand-written backward and the acting pass's :class:`LSTMRecord`),
``lstm_kernels`` and ``act_kernels`` (the numba passes). Equal to :mod:`evo_ued.student.reference`
to float round-off (tests/test_student_network.py, tests/test_ppo.py).

Nothing is imported here: ``network`` imports ``fast.lstm`` and ``fast.actor`` imports ``network``.
"""
