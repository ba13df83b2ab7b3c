# Wire-compatible with ackermann_msgs/AckermannDriveStamped (MD5 1fd5d7f58889cefd44d29f6653240d0c).
Header header
AckermannDrive drive
