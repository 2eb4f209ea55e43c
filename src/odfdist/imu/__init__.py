"""Aligning a real IMU at rest: logs in the field's formats (:mod:`.log`), sensor grades
(:mod:`.grade`), coarse alignment (:mod:`.coarse`), strapdown mechanization at a fixed
position (:mod:`.strapdown`), fine alignment by the ODF and its peers (:mod:`.align`), and
stationary logs with truth (:mod:`.simulate`).  Numerics: nothing here imports the runtime."""
