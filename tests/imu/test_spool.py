"""Reading a live stream's spool while it grows (imu.log.read_log(growing=True))."""

import pytest



def test_a_growing_spool_is_read_to_its_last_whole_line(tmp_path):
    """A live stream's spool is read while its recorder appends: with ``growing`` the half-written
    last line is left for later; without, the same file is refused naming the row (a finished csv
    with a cut row is corrupt)."""
    from odfdist.errors import InputError
    from odfdist.imu.log import read_log

    path = tmp_path / "spool.csv"
    rows = "\n".join(f"{k * 0.01:.2f},0,0,0.0000729,0,0,-9.8" for k in range(50))
    path.write_text("time (s),gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z\n" + rows + "\n0.50,0,0,")
    log = read_log(path, "csv", growing=True)
    assert log.samples == 50 and log.time_s[-1] == pytest.approx(0.49)
    with pytest.raises(InputError, match="row 52: 4 values, the header has 7"):
        read_log(path, "csv")
