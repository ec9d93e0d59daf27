# A time-stamped AckermannDrive (see AckermannDrive.msg).
std_msgs/Header header
AckermannDrive drive
